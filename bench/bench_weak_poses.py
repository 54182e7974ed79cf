"""Benchmark: time per frame of the weak-pose stage against the matching stage, in one process.

Runs ``match_pairs.main`` and ``weak_poses.main`` one after the other on the same cached features (imports
done before timing), for the embedded dataset (stereo source) and, if present, the real KITTI sample (mono).
The SIFT of the stereo partner belongs to the features stage (``extract_features`` for ``features_stereo.h5``) and is not counted.

    python bench/bench_weak_poses.py [--frames 100]

Rows: the embedded sequence with the stereo and the mono source (the same features and matches), and the KITTI
sample from its first frame (mono; at most its 160 frames).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from kitti_sample import kitti_sample_manifest  # noqa: E402

from preprocess.data import synthetic  # noqa: E402
from preprocess.stages import features, match_pairs, weak_poses  # noqa: E402


def run(name, man, ds, seq, tmp, stereo, frames, source=None):
    """One row: the match stage, then the weak-pose stage (``source`` as the manifest's default if None)."""
    if not (tmp / f"{name}_f.h5").exists():
        features.main({}, man, ds, seq, tmp / f"{name}_f.h5")
    if stereo and not (tmp / f"{name}_fs.h5").exists():
        features.main({}, man, ds, seq, tmp / f"{name}_fs.h5", stereo=True)
    t = time.perf_counter()
    match_pairs.main({}, tmp / f"{name}_f.h5", tmp / f"{name}_m.h5", threads=2)
    t_match = time.perf_counter() - t
    t = time.perf_counter()
    out = weak_poses.main(
        {} if source is None else dict(source=source),
        man,
        ds,
        seq,
        tmp / f"{name}_f.h5",
        tmp / f"{name}_m.h5",
        tmp / f"{name}_w.h5",
        tmp / f"{name}_w.txt",
        stereo_h5=(tmp / f"{name}_fs.h5") if stereo else None,
    )
    t_weak = time.perf_counter() - t
    ev = out["evaluation"] or {}
    ate = (ev.get("ate_sim3") or {}).get("rmse", float("nan"))
    vo = out["result"].get("vo") or {}
    extra = f"{vo['keyframes']} keyframes, {vo['ba_iterations']} BA iterations" if vo.get("used") else ""
    return name, frames, 1e3 * t_match / frames, 1e3 * t_weak / frames, out["result"]["source"], ate, extra


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=100, help="frames per sequence (the KITTI sample has 160)")
    a = p.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmpd:
        tmp = Path(tmpd)
        synthetic.generate_sequence(tmp / "data", "00", dict(seed=0, width=832, height=256, num_frames=a.frames))
        man = synthetic.write_manifest(tmp / "s.yaml", tmp / "data")
        rows.append(run("embedded 832x256", man, "s", "00", tmp, True, a.frames))
        rows.append(run("embedded 832x256", man, "s", "00", tmp, True, a.frames, source="mono"))
        km = kitti_sample_manifest(tmp / "k.yaml", a.frames)
        if km is not None:
            rows.append(run("KITTI 07 1226x370", km, "k", "07", tmp, False, min(160, a.frames)))
    print(
        "\n| data | frames | match + verify ms/frame | weak poses ms/frame | ratio | source | weak ATE Sim(3) RMSE m | VO |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, n, tm, tw, src, ate, extra in rows:
        print(f"| {name} | {n} | {tm:.1f} | {tw:.1f} | {tw / tm:.0%} | {src} | {ate:.3f} | {extra} |")


if __name__ == "__main__":
    main()
