"""Benchmark: our bundle adjuster against pycolmap's (Ceres) on the mono VO's own problems, in one process.

Runs the mono weak-pose stage once on the real KITTI sample (features and matches computed into a temporary
folder), records every bundle adjustment it asks for (the sliding windows and the final global one), then
solves each again with ``bundle_adjustment.bundle_adjust`` and with ``colmap_bundle_adjustment`` (Huber 1 px,
the same fixed cameras and iteration limit, one thread) from the same start, and prints their times and the
Huber cost each reaches. The final self-calibrating adjustment runs against pycolmap's SIMPLE_RADIAL camera with
only k1 refined and inner iterations; its row gives both k1s and how far the two solutions' centres differ.

    python bench/bench_bundle_adjustment.py [--frames 160]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parent.parent

from kitti_sample import kitti_sample_manifest  # noqa: E402

from preprocess.stages import features, match_pairs, weak_poses  # noqa: E402
from preprocess.vo import bundle_adjustment, monocular  # noqa: E402
from preprocess.vo.colmap_bundle_adjustment import bundle_adjust_colmap  # noqa: E402


def record_problems(man, tmp, frames):
    """The bundle adjustments (arguments) the mono VO runs on the sample's first ``frames`` frames."""
    features.main({}, man, "k", "07", tmp / "f.h5")
    match_pairs.main({}, tmp / "f.h5", tmp / "m.h5", threads=2)
    problems, solve = [], monocular.bundle_adjust

    def recording(*args, **kwargs):
        problems.append((args, kwargs))
        return solve(*args, **kwargs)

    monocular.bundle_adjust = recording
    try:
        weak_poses.main(dict(source="mono"), man, "k", "07", tmp / "f.h5", tmp / "m.h5", tmp / "w.h5", tmp / "w.txt")
    finally:
        monocular.bundle_adjust = solve
    return problems


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=160, help="frames of the KITTI sample to run the VO on")
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmpd:
        tmp = Path(tmpd)
        man = kitti_sample_manifest(tmp / "k.yaml", a.frames)
        if man is None:
            sys.exit("../shared/data/kitti_odometry_07_first160: the KITTI sample is not there")
        problems = record_problems(man, tmp, a.frames)
    rows = {}
    for (T, X, obs, K, fixed, conf), kwargs in problems:
        k1 = kwargs.get("k1")
        kind = "global, self-calibrating k1" if k1 is not None else ("window" if len(T) <= 7 else "global")
        t = time.perf_counter()
        T1, _, info = bundle_adjustment.bundle_adjust(T, X, obs, K, fixed, conf, k1=k1)
        t_ours = time.perf_counter() - t
        t = time.perf_counter()
        T2, X2, _, k1_colmap = bundle_adjust_colmap(T, X, obs, K, fixed, conf["huber_px"], conf["max_iterations"], k1)
        t_colmap = time.perf_counter() - t
        zero = dict(max_iterations=0)
        cost_colmap = bundle_adjustment.bundle_adjust(T2, X2, obs, K, fixed, zero, k1=k1_colmap)[2]["cost"]
        r = rows.setdefault(kind, dict(n=0, obs=0, ours=0.0, colmap=0.0, cost0=0.0, cost=0.0, cost_colmap=0.0))
        r["n"] += 1
        r["obs"] += info["observations"]
        r["ours"] += t_ours
        r["colmap"] += t_colmap
        r["cost0"] += info["initial_cost"]
        r["cost"] += info["cost"]
        r["cost_colmap"] += cost_colmap
        if k1 is not None:
            centre = lambda A: np.einsum("nji,nj->ni", A[:, :3, :3], -A[:, :3, 3])  # noqa: E731
            r["k1"] = f"k1 {info['k1']:.6f} (sigma/px {info['k1_sigma_per_px']:.2e}) / {k1_colmap:.6f}"
            r["k1"] += f"; centres differ by {np.abs(centre(T1) - centre(T2)).max():.2e} at most"
    print(
        "\n| problems | count | observations | ours s | pycolmap s | ratio | Huber cost: start / ours / pycolmap | k1: ours / pycolmap |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for kind, r in rows.items():
        print(
            f"| {kind} | {r['n']} | {r['obs']} | {r['ours']:.2f} | {r['colmap']:.2f} | {r['colmap'] / r['ours']:.2f}x |"
            f" {r['cost0']:.0f} / {r['cost']:.0f} / {r['cost_colmap']:.0f} | {r.get('k1', '-')} |"
        )


if __name__ == "__main__":
    main()
