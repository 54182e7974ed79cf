"""Benchmark: the mono VO's trajectory beside pycolmap's incremental mapper, on the same features and matches.

Both run on one sequence's ``features.h5`` and ``matches.h5`` (from ``snakemake ... all`` with that manifest):
the weak-pose stage with ``source: mono`` (``preprocess.stages.weak_poses.main``) and
``preprocess.vo.colmap_mapper.incremental_mapping`` (one shared PINHOLE camera with the sequence's K, held fixed;
the verified matches as two-view geometries; one thread each). Prints one table: method, seconds, models, frames
registered, and ATE Sim(3) RMSE (metres, and as a share of the path) against the ground truth, of each model
on its own frames and of the VO on the same frames (so the two are scored on the same stretch).

    python bench/bench_mapper.py --manifest workflow/manifests/kitti07_sample.yaml --dataset kitti07 --sequence 07
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from preprocess.data.datasets import resolve_sequence  # noqa: E402
from preprocess.geometry import trajectory  # noqa: E402
from preprocess.stages import weak_poses  # noqa: E402
from preprocess.vo import colmap_mapper  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--manifest", type=Path, required=True, help="data manifest of the sequence")
    ap.add_argument("--dataset", required=True, help="dataset name in the manifest")
    ap.add_argument("--sequence", required=True, help="sequence name")
    ap.add_argument("--results", type=Path, default=Path("results"), help="folder of results/{dataset}/{sequence}")
    args = ap.parse_args(argv)
    folder = args.results / args.dataset / args.sequence
    features, matches = folder / "features.h5", folder / "matches.h5"
    _, seq = resolve_sequence(args.manifest, args.dataset, args.sequence)
    if seq.poses is None:
        raise SystemExit(f"{args.manifest}: {args.dataset}/{args.sequence} has no ground-truth poses to score")
    gt = np.linalg.inv(seq.poses[0]) @ seq.poses
    path = float(trajectory.path_lengths(gt)[-1])
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        ours = weak_poses.main(
            dict(source="mono"), args.manifest, args.dataset, args.sequence, features, matches,
            Path(tmp) / "w.h5", Path(tmp) / "w.txt",
        )["result"]["absolute"]  # fmt: skip
        t_ours = time.perf_counter() - start
        runs = []
        for radial in (True, False):
            start = time.perf_counter()
            models = colmap_mapper.incremental_mapping(
                seq, features, matches, Path(tmp) / f"colmap{int(radial)}", dict(radial=radial)
            )
            runs.append((radial, time.perf_counter() - start, models))

    def ate(est, frames):
        return trajectory.ate(est, gt[frames], "sim3")["rmse"]

    every = np.arange(len(gt))
    print(f"{args.dataset}/{args.sequence}: {len(gt)} frames, {path:.1f} m")
    print("| method | s | models | frames registered | ATE Sim(3) (m) | ATE / path | VO on the same frames (m) |")
    print("|---|---|---|---|---|---|---|")
    print(
        f"| mono VO | {t_ours:.1f} | 1 | {len(gt)} | {ate(ours, every):.3f} | {100 * ate(ours, every) / path:.2f} % | - |"
    )
    for radial, seconds, models in runs:
        for k, m in enumerate(models):
            model, params = m["camera"]
            label = f"pycolmap incremental mapper, {model}" + (f" (k1 {params[-1]:.4f})" if radial else "")
            label = label if k == 0 else f"  its model {k + 1}"
            span = float(trajectory.path_lengths(gt[m["frames"]])[-1])
            a = ate(m["absolute"], m["frames"]) if len(m["frames"]) >= 3 else float("nan")
            print(
                f"| {label} | {f'{seconds:.1f}' if k == 0 else '-'} | {len(models) if k == 0 else '-'} "
                f"| {len(m['frames'])} (frames {m['frames'][0]}-{m['frames'][-1]}) | {a:.3f} "
                f"| {100 * a / max(span, 1e-9):.2f} % of {span:.0f} m | {ate(ours[m['frames']], m['frames']):.3f} |"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
