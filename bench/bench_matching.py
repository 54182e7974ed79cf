"""Benchmark: SIFT, matching and verification per KITTI-sized frame, against the plain OpenCV way.

Plain way: cv2.BFMatcher(NORM_L2).knnMatch(k=2) + Lowe ratio 0.8, then cv2.findFundamentalMat(FM_RANSAC,
1 px, 0.999). Ours: the pipeline's matcher (exact mutual NN + ratio 0.8, one GEMM per row block) and
8-point RANSAC (Sampson 1 px, MSAC, LM local optimisation). Both run in this process on the same
keypoints; pose accuracy is the rotation / translation-direction error of the pose recovered from F
(E = K^T F K) against ground truth. The float32 GEMM rate is measured in the same run.

Data: (1) a synthetic KITTI-sized sequence (1241 x 376) rendered here, SIFT capped at 8000 keypoints with
a contrast threshold low enough to reach the cap; (2) the real KITTI sample if present (its natural
keypoint count with the pipeline's default SIFT settings).

    python bench/bench_matching.py [--pairs 10] [--threads 2]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

REPO = Path(__file__).resolve().parent.parent

from preprocess.data import synthetic  # noqa: E402
from preprocess.data.datasets import load_sequence  # noqa: E402
from preprocess.data.sequence import read_image  # noqa: E402
from preprocess.geometry.matching import match_descriptors  # noqa: E402
from preprocess.geometry.ransac import pair_seed, ransac_fundamental  # noqa: E402
from preprocess.geometry.two_view import fundamental_pose_errors, relative_pose  # noqa: E402
from preprocess.stages.features import extract, make_sift  # noqa: E402


def gemm_rate(n=8000, k=130, reps=5) -> dict:
    """float32 GEMM rate (GFLOP/s): the 8000 x 130 x 8000 product whole, and in 512-row blocks; best of reps."""
    A, B = torch.randn(n, k), torch.randn(k, n)
    out = {}
    for name, fn in (("whole", lambda: A @ B), ("blocks", lambda: [A[r : r + 512] @ B for r in range(0, n, 512)])):
        fn()
        best = min(_timed(fn) for _ in range(reps))
        out[name] = 2.0 * n * n * k / best / 1e9
    return out


def _timed(fn):
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def plain_way(fa, fb):
    bf = cv2.BFMatcher(cv2.NORM_L2)
    t0 = time.perf_counter()
    knn = bf.knnMatch(fa["descriptors"].astype(np.float32), fb["descriptors"].astype(np.float32), k=2)
    good = [m[0] for m in knn if len(m) == 2 and m[0].distance < 0.8 * m[1].distance]
    t1 = time.perf_counter()
    xi = np.float64([fa["keypoints"][m.queryIdx] for m in good])
    xj = np.float64([fb["keypoints"][m.trainIdx] for m in good])
    F, mask = cv2.findFundamentalMat(xi, xj, cv2.FM_RANSAC, 1.0, 0.999)
    t2 = time.perf_counter()
    return xi, xj, F, mask.ravel().astype(bool), t1 - t0, t2 - t1


def ours(fa, fb, key, precision="fp32"):
    t0 = time.perf_counter()
    m, _ = match_descriptors(fa["descriptors"], fb["descriptors"], precision=precision)
    t1 = time.perf_counter()
    xi, xj = fa["keypoints"][m[:, 0]].astype(np.float64), fb["keypoints"][m[:, 1]].astype(np.float64)
    r = ransac_fundamental(xi, xj, seed=pair_seed(0, key))
    t2 = time.perf_counter()
    return xi, xj, r["F"], r["inliers"], t1 - t0, t2 - t1


def run_dataset(name, seq, sift, pairs):
    feats, t_sift = [], []
    for k in range(pairs + 1):
        img = read_image(seq.image_paths[k], gray=True)
        t = time.perf_counter()
        feats.append(extract(sift, img))
        t_sift.append(time.perf_counter() - t)
    rows = {"ours fp32": [], "ours int8": [], "plain": []}
    identical = True
    for k in range(pairs):
        T = relative_pose(seq.poses[k], seq.poses[k + 1])
        m32 = match_descriptors(feats[k]["descriptors"], feats[k + 1]["descriptors"], precision="fp32")[0]
        m8 = match_descriptors(feats[k]["descriptors"], feats[k + 1]["descriptors"], precision="int8")[0]
        identical &= np.array_equal(m32, m8)
        for label, fn in (
            ("ours fp32", lambda: ours(feats[k], feats[k + 1], f"{k}/{k + 1}")),
            ("ours int8", lambda: ours(feats[k], feats[k + 1], f"{k}/{k + 1}", "int8")),
            ("plain", lambda: plain_way(feats[k], feats[k + 1])),
        ):
            xi, xj, F, inl, tm, tv = fn()
            rot, tdir = fundamental_pose_errors(F, xi[inl], xj[inl], seq.K, T)
            rows[label].append((tm, tv, rot, tdir, len(xi), int(inl.sum())))
    kp = np.mean([len(f["keypoints"]) for f in feats])
    return dict(
        name=name,
        size=f"{seq.image_size[0]}x{seq.image_size[1]}",
        keypoints=kp,
        sift_ms=1e3 * np.median(t_sift),
        rows=rows,
        identical=identical,
    )


def peak_rss_match(features_h5, n_frames, tmp):
    """Peak resident memory (MB) of the match stage on the first n_frames frames of a features file."""
    code = (
        "import h5py, sys, resource\n"
        "from preprocess.stages import match_pairs\nfrom preprocess.utils import h5io\n"
        f"src = h5py.File({str(features_h5)!r}, 'r')\n"
        f"ids = h5io.frame_ids(src)[:{n_frames}]\n"
        f"with h5io.atomic_h5({str(tmp / 'f.h5')!r}, {{}}, 'x', 'features') as f:\n"
        "    for i in ids: src.copy(src[i], f, name=i)\n"
        f"match_pairs.main({{}}, {str(tmp / 'f.h5')!r}, {str(tmp / 'm.h5')!r}, 2)\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--pairs", type=int, default=10, help="adjacent pairs per dataset")
    p.add_argument("--threads", type=int, default=2, help="torch and OpenCV threads")
    p.add_argument("--json", type=Path, help="also write the figures here")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    cv2.setNumThreads(a.threads)
    results = []
    with tempfile.TemporaryDirectory() as tmpd:
        tmp = Path(tmpd)
        conf = dict(
            seed=1,
            width=1241,
            height=376,
            num_frames=a.pairs + 1,
            exposure_changes=True,
            vignetting=True,
            specular=True,
            moving_objects=True,
            occlusions=True,
            noise_std=0.004,
        )
        synthetic.generate_sequence(tmp / "synth", "00", conf)
        ds = dict(
            format="synthetic", root=str(tmp / "synth"), sequences=["00"], camera="image_2", splits={"train": ["00"]}
        )
        seq = load_sequence(ds, "synthetic", "00")
        results.append(
            run_dataset("synthetic 8000 kp", seq, make_sift(dict(nfeatures=8000, contrast_threshold=0.002)), a.pairs)
        )
        sample = REPO.parent / "shared" / "data" / "kitti_odometry_07_first160"
        if sample.is_dir():
            ds = dict(
                format="kitti_odometry", root=str(sample), sequences=["07"], camera="image_0", splits={"train": ["07"]}
            )
            kseq = load_sequence(ds, "kitti07", "07")
            kseq.image_paths, kseq.poses = kseq.image_paths[40:], kseq.poses[40:]  # frames 40+: the car moves
            results.append(run_dataset("KITTI 07 (default SIFT)", kseq, make_sift({}), a.pairs))
        rate = gemm_rate()
        # memory does not grow with sequence length: match stage on 6 and on 11 frames of the synthetic set
        from preprocess.stages import features

        man = tmp / "m.yaml"
        man.write_text(
            json.dumps(
                {
                    "datasets": {
                        "s": dict(
                            ds,
                            format="synthetic",
                            root=str(tmp / "synth"),
                            sequences=["00"],
                            camera="image_2",
                            splits={"train": ["00"]},
                        )
                    }
                }
            )
        )
        features.main(dict(nfeatures=8000, contrast_threshold=0.002), man, "s", "00", tmp / "features.h5")
        rss = {n: peak_rss_match(tmp / "features.h5", n, tmp) for n in (4, a.pairs + 1)}
    print(
        f"\nfloat32 GEMM rate, this process: {rate['whole']:.0f} GFLOP/s (whole 8000x130x8000), "
        f"{rate['blocks']:.0f} GFLOP/s (512-row blocks); torch threads {a.threads}"
    )
    print(
        "\n| data | image | kp/frame | SIFT ms/frame | method | match ms/pair | verify ms/pair | total ms | "
        "speed-up | GEMM share | rot err deg (median) | t-dir err deg (median) | putative | inliers |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    figures = {"gemm_gflops": rate, "peak_rss_mb": rss, "datasets": []}
    for r in results:
        med = {k: np.median(np.array(v), axis=0) for k, v in r["rows"].items()}
        base = med["plain"][0] + med["plain"][1]
        for label in ("plain", "ours fp32", "ours int8"):
            tm, tv, rot, tdir, put, inl = med[label]
            flops = 2.0 * r["keypoints"] ** 2 * 130
            share = flops / tm / 1e9 / max(rate.values())
            print(
                f"| {r['name']} | {r['size']} | {r['keypoints']:.0f} | {r['sift_ms']:.0f} | {label} | {1e3 * tm:.0f} | "
                f"{1e3 * tv:.1f} | {1e3 * (tm + tv):.0f} | {base / (tm + tv):.2f}x | {share:.0%} | {rot:.4f} | "
                f"{tdir:.3f} | {put:.0f} | {inl:.0f} |"
            )
        figures["datasets"].append(
            {
                "name": r["name"],
                "keypoints": r["keypoints"],
                "sift_ms": r["sift_ms"],
                **{f"{k}_median": v.tolist() for k, v in med.items()},
            }
        )
    print("\nGEMM share = descriptor-product FLOPs (2 x N x N x 130) / match time / best float32 GEMM rate above.")
    print(
        "ours int8: the product on int8 units (offset descriptors, exact integer distances; the default where "
        "the CPU has them); matches identical to ours fp32: "
        + ", ".join(f"{r['name']} {'yes' if r['identical'] else 'NO'}" for r in results)
    )
    print("Peak RSS of the match stage: " + ", ".join(f"{n} frames {v:.0f} MB" for n, v in rss.items()))
    if a.json:
        a.json.write_text(json.dumps(figures, indent=1, default=float))


if __name__ == "__main__":
    main()
