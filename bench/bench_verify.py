"""Benchmark: where the fundamental-matrix verification spends its time, before and after, and its accuracy.

On the same matches of real KITTI pairs (the sample in ../shared/data, every 5th adjacent pair) and of the
embedded dataset (rendered here), in this process:

- ours: ``ransac_fundamental`` split into its phases by timing its refinement functions (hypotheses =
  minimal 8-point samples + MSAC scoring, i.e. the rest; refit = the least-squares / IRLS 8-point refits, in
  the baseline revision only; LM = the Levenberg-Marquardt Sampson refinement);
- ours at ``--baseline-rev`` (default: the commit before the verification speed-up): the same function of
  that git revision, loaded from ``git show`` into this process under another module name;
- pycolmap's ``estimate_fundamental_matrix`` with options matched to ours (1 px, confidence 0.999, no minimum
  of trials, the plain adaptive stopping rule, at most 20,000 trials: ``MATCHED_COLMAP``), and with its own
  defaults (confidence 0.9999, at least 1,000 trials, 3x the adaptive count) for reference;
- OpenCV's ``findFundamentalMat`` with ``FM_RANSAC`` and with ``USAC_ACCURATE`` (1 px, confidence 0.999).

The ratios compare like with like against pycolmap with matched options.

Accuracy: median rotation / translation-direction error (deg) of the pose recovered from each F against the
ground truth. Medians over the pairs, milliseconds per pair.

    python bench/bench_verify.py [--threads 1] [--baseline-rev c22779a]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the match stage runs it

import argparse  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import types  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]

from preprocess.data import synthetic  # noqa: E402
from preprocess.data.datasets import load_sequence  # noqa: E402
from preprocess.data.sequence import read_image  # noqa: E402
from preprocess.geometry import ransac  # noqa: E402
from preprocess.geometry.matching import match_descriptors  # noqa: E402
from preprocess.geometry.two_view import fundamental_pose_errors, relative_pose  # noqa: E402
from preprocess.stages.features import extract, make_sift  # noqa: E402


def module_at_revision(rev: str, path: str, name: str, replace: dict | None = None) -> types.ModuleType:
    """The module ``path`` as it was at git revision ``rev``, executed as ``name``; ``replace`` maps module names
    its imports should resolve to other (already loaded) modules while it runs."""
    source = subprocess.run(["git", "show", f"{rev}:{path}"], cwd=REPO, check=True, capture_output=True, text=True)
    mod = types.ModuleType(name)
    mod.__file__ = f"{rev}:{path}"
    saved = {k: sys.modules.get(k) for k in replace or {}}
    sys.modules.update(replace or {})
    sys.modules[name] = mod
    try:
        exec(compile(source.stdout, mod.__file__, "exec"), mod.__dict__)
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v
    return mod


class PhaseTimer:
    """Wraps functions of a module to add their wall time to named phases."""

    def __init__(self, module, phases: dict):
        self.module, self.phases, self.spent = module, phases, {}

    def __enter__(self):
        self.saved = {}
        for phase, fname in self.phases.items():
            fn = getattr(self.module, fname)
            self.saved[fname] = fn

            def timed(*a, _fn=fn, _phase=phase, **k):
                t = time.perf_counter()
                try:
                    return _fn(*a, **k)
                finally:
                    self.spent[_phase] = self.spent.get(_phase, 0.0) + time.perf_counter() - t

            setattr(self.module, fname, timed)
        return self

    def __exit__(self, *exc):
        for fname, fn in self.saved.items():
            setattr(self.module, fname, fn)


def pairs_of(seq, starts, sift):
    out = []
    for i in starts:
        fa, fb = (extract(sift, read_image(seq.image_paths[k], gray=True)) for k in (i, i + 1))
        m, _ = match_descriptors(fa["descriptors"], fb["descriptors"])
        xi, xj = fa["keypoints"][m[:, 0]].astype(np.float64), fb["keypoints"][m[:, 1]].astype(np.float64)
        out.append((i, xi, xj, relative_pose(seq.poses[i], seq.poses[i + 1])))
    return out


def run(name, seq, pairs, estimators, reps):
    rows = []
    for label, fn, phases in estimators:
        times, phase_ms, errs, inliers = [], {}, [], []
        for i, xi, xj, T in pairs:
            best, spent = np.inf, {}
            for _ in range(reps):
                t = time.perf_counter()
                if phases is None:
                    F, inl = fn(xi, xj, i)
                    spent_now = {}
                else:
                    with PhaseTimer(*phases) as pt:
                        F, inl = fn(xi, xj, i)
                    spent_now = pt.spent
                dt = time.perf_counter() - t
                if dt < best:
                    best, spent = dt, spent_now
            times.append(best)
            for k, v in spent.items():
                phase_ms.setdefault(k, []).append(v)
            errs.append(fundamental_pose_errors(F, xi[inl], xj[inl], seq.K, T))
            inliers.append(int(inl.sum()))
        ms = {k: 1e3 * np.median(v) for k, v in phase_ms.items()}
        total = 1e3 * np.median(times)
        if phases is not None:
            ms["hypotheses"] = total - sum(ms.values())
        e = np.median(np.array(errs), 0)
        rows.append(dict(data=name, method=label, total=total, phases=ms, rot=e[0], tdir=e[1], inl=np.median(inliers)))
    return rows


# pycolmap's RANSAC with the options of ours (preprocess.geometry.ransac.ransac_fundamental's defaults)
MATCHED_COLMAP = dict(
    max_error=1.0, confidence=0.999, min_num_trials=0, dyn_num_trials_multiplier=1.0, max_num_trials=20000
)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=1, help="OpenCV threads (BLAS runs one, as in the match stage)")
    p.add_argument("--baseline-rev", default="c22779a", help="git revision whose ransac_fundamental is the baseline")
    p.add_argument("--reps", type=int, default=3, help="runs per pair; the fastest counts")
    a = p.parse_args()
    cv2.setNumThreads(a.threads)
    import pycolmap

    pycolmap.logging.minloglevel = 2
    old_two_view = module_at_revision(a.baseline_rev, "preprocess/geometry/two_view.py", "baseline_two_view")
    old = module_at_revision(
        a.baseline_rev,
        "preprocess/geometry/ransac.py",
        "baseline_ransac",
        {"preprocess.geometry.two_view": old_two_view},
    )

    def ours(mod):
        def fn(xi, xj, i):
            r = mod.ransac_fundamental(xi, xj, threshold=1.0, seed=mod.pair_seed(0, str(i)))
            return r["F"], r["inliers"]

        return fn

    def colmap(**options):
        def fn(xi, xj, i):
            opts = pycolmap.RANSACOptions(random_seed=0, **options)
            r = pycolmap.estimate_fundamental_matrix(xi, xj, opts)
            return r["F"], np.asarray(r["inlier_mask"]).ravel().astype(bool)

        return fn

    def opencv(method):
        def fn(xi, xj, i):
            F, mask = cv2.findFundamentalMat(xi, xj, method, 1.0, 0.999)
            return F, mask.ravel().astype(bool)

        return fn

    refine = {"LM": "refine_sampson"}
    estimators = [
        (f"ours at {a.baseline_rev}", ours(old), (old, {"refit": "eight_point", "LM": "refine_sampson"})),
        ("ours", ours(ransac), (ransac, refine)),
        ("pycolmap", colmap(**MATCHED_COLMAP), None),
        ("pycolmap, its defaults", colmap(max_error=1.0), None),
        ("OpenCV FM_RANSAC", opencv(cv2.FM_RANSAC), None),
        ("OpenCV USAC_ACCURATE", opencv(cv2.USAC_ACCURATE), None),
    ]
    rows = []

    sample = REPO.parent / "shared" / "data" / "kitti_odometry_07_first160"
    if sample.is_dir():
        ds = dict(format="kitti_odometry", root=str(sample), sequences=["07"], camera="image_0", splits={"t": ["07"]})
        seq = load_sequence(ds, "kitti07", "07")
        rows += run("KITTI 07 sample", seq, pairs_of(seq, range(0, 159, 5), make_sift({})), estimators, a.reps)
    with tempfile.TemporaryDirectory() as tmp:
        synthetic.generate_sequence(Path(tmp), "00", dict(seed=11, width=832, height=256, num_frames=13))
        ds = dict(format="synthetic", root=tmp, sequences=["00"], camera="image_2", splits={"t": ["00"]})
        seq = load_sequence(ds, "synthetic", "00")
        rows += run("embedded 832x256", seq, pairs_of(seq, range(12), make_sift({})), estimators, a.reps)
    print(f"threads {a.threads}; medians over pairs of the fastest of {a.reps} runs, ms per pair\n")
    print(
        "| data | method | matches' inliers | hypotheses ms | refit ms | LM ms | total ms | vs baseline "
        "| rot err deg | t-dir err deg | rot err vs pycolmap | time vs pycolmap |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for data in dict.fromkeys(r["data"] for r in rows):
        group = [r for r in rows if r["data"] == data]
        base, col = group[0], next(r for r in group if r["method"] == "pycolmap")
        for r in group:
            ph = r["phases"]
            cells = [f"{ph[k]:.2f}" if k in ph else "" for k in ("hypotheses", "refit", "LM")]
            print(
                f"| {data} | {r['method']} | {r['inl']:.0f} | {' | '.join(cells)} | {r['total']:.2f} | "
                f"{base['total'] / r['total']:.2f}x | {r['rot']:.4f} | {r['tdir']:.3f} | {r['rot'] / col['rot']:.2f} | "
                f"{r['total'] / col['total']:.2f} |"
            )


if __name__ == "__main__":
    main()
