"""Benchmark: every preprocessing stage's cost per frame against the sequence length, with the accuracy beside it.

For each length (``--frames``) the embedded generator renders one sequence of that many frames with the default
dataset's settings (``data_manifest.yaml``: its size, driving speeds, turns and nuisances; ``--width`` renders
at another width, the height at the default's aspect ratio, so the generator's range of sizes from 320 to
KITTI's 1,242 can be checked) and the workflow itself (``snakemake`` on a manifest of its own, in
``--workdir``/N, or N_wW at another width) runs the preprocessing stages of ``all`` on it:
render, validation, SIFT on both cameras, matching, the stereo weak poses, the training cache, and the
monocular weak poses (the keyframe VO) of the same frames. Each job's seconds and peak resident memory are
the workflow's own ``benchmarks/*.tsv``. The training and the evaluation do not depend on the length (a step
reads a fixed batch), so they are not run here: ``bench/bench_train.py`` measures a step.

Prints one table: frames, stage, seconds, seconds per frame and its ratio to the shortest run's, peak memory
(MB), and for the weak poses the fallback counts, the constant-velocity share, ATE Sim(3) as a share of the
path, the mono VO's keyframes and global-adjustment observations and KITTI's t_rel (after the least-squares
scale). Then the targets: every stage's per-frame time within 1.5x from the shortest to the longest run, the
peak memory at most 4 GB, at most 2 % of the frames constant velocity and ATE at most 1 % of the path.

    python bench/bench_scale.py [--frames 100 500 2000 5000] [--width 416] [--cores 2] [--workdir results/bench/scale]
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parent.parent
STAGES = [  # (label, dataset key, benchmark file under benchmarks/{dataset}/00/)
    ("render", None, None),
    ("SIFT, left", "scale", "extract_features.tsv"),
    ("SIFT, right", "scale", "extract_features_stereo.tsv"),
    ("matching", "scale", "match_pairs.tsv"),
    ("weak poses, stereo", "scale", "weak_poses.tsv"),
    ("training cache", "scale", "build_cache.tsv"),
    ("weak poses, mono VO", "scale_mono", "weak_poses.tsv"),
]
MAX_RATIO, MAX_MEMORY_MB, MAX_CV_SHARE, MAX_ATE_SHARE = 1.5, 4000.0, 0.02, 0.01


def default_synthetic_entry() -> dict:
    """The default manifest's (``data_manifest.yaml``) synthetic dataset entry."""
    default = yaml.safe_load((REPO / "data_manifest.yaml").read_text())["datasets"]
    return next(e for e in default.values() if e["format"] == "synthetic")


def render_size(width: int | None, synthetic: dict | None = None) -> tuple[int, int]:
    """(width, height) in pixels: the generator settings' (``synthetic``, default: the default dataset's), or
    ``width`` with the height at their aspect ratio (rounded to an even number of pixels)."""
    gen = synthetic if synthetic is not None else default_synthetic_entry()["synthetic"]
    w0, h0 = int(gen["width"]), int(gen["height"])
    if width is None:
        return w0, h0
    return int(width), 2 * round(width * h0 / w0 / 2)


def manifest(frames: int, width: int | None = None) -> dict:
    """The default dataset's entry with one sequence of ``frames`` frames (at ``render_size(width)``), once
    with stereo weak poses and once with the mono VO (the same root: rendered once)."""
    entry = default_synthetic_entry()
    w, h = render_size(width, entry["synthetic"])
    base = dict(
        format="synthetic",
        root="resources/synthetic",
        sequences=["00"],
        camera=entry["camera"],
        cache=entry["cache"],
        splits={"train": ["00"]},
        synthetic=dict(entry["synthetic"], num_frames=frames, width=w, height=h),
    )
    return dict(
        datasets=dict(
            scale=dict(base, stereo_camera=entry["stereo_camera"]), scale_mono=dict(base, weak_pose_source="mono")
        )
    )


def run_workflow(workdir: Path, frames: int, cores: int, width: int | None = None) -> float:
    workdir.mkdir(parents=True, exist_ok=True)
    (workdir / "manifest.yaml").write_text(yaml.safe_dump(manifest(frames, width), sort_keys=False))
    targets = [
        "results/scale/00/train_cache.h5",
        "results/scale/00/weak_poses_eval.json",
        "results/scale_mono/00/weak_poses_eval.json",
    ]
    snakemake = Path(sys.executable).with_name("snakemake")
    cmd = [str(snakemake), *targets, "--snakefile", str(REPO / "Snakefile"), "--directory", str(workdir)]
    cmd += ["--configfile", str(REPO / "workflow" / "config.yaml"), "--cores", str(cores), "--quiet", "rules"]
    cmd += ["--config", "manifest=manifest.yaml"]
    start = time.perf_counter()
    subprocess.run(cmd, check=True)
    return time.perf_counter() - start


def read_benchmark(path: Path) -> tuple[float, float]:
    """(seconds, peak resident MB) of a Snakemake benchmark file."""
    with open(path) as f:
        row = next(csv.DictReader(f, delimiter="\t"))
    return float(row["s"]), float(row["max_rss"])


def weak_pose_figures(path: Path) -> dict:
    ev = json.loads(path.read_text())
    counts = ev["fallbacks"]
    vo = ev.get("vo") or {}
    ate = ev["ate_sim3"]["rmse"] if ev.get("ate_sim3") else float("nan")
    return dict(
        cv_share=counts.get("constant_velocity", 0) / max(ev["frames"] - 1, 1),
        fallbacks={k: v for k, v in counts.items() if v and k not in ("pnp", "f_direction")},
        ate_share=ate / max(ev["path_length_m"], 1e-9),
        path_m=ev["path_length_m"],
        keyframes=vo.get("keyframes"),
        observations=(vo.get("global_ba") or {}).get("observations"),
        t_rel=(ev.get("kitti") or {}).get("t_rel_percent"),
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, nargs="+", default=[100, 500, 2000, 5000], help="sequence lengths")
    ap.add_argument("--width", type=int, help="render width in pixels (default: the default dataset's)")
    ap.add_argument("--cores", type=int, default=2, help="snakemake --cores of each run")
    ap.add_argument("--workdir", type=Path, default=REPO / "results" / "bench" / "scale", help="one folder per length")
    args = ap.parse_args(argv)
    rows = []
    size = render_size(args.width)
    print(f"render size {size[0]} x {size[1]}", flush=True)
    for n in sorted(args.frames):
        wd = args.workdir.resolve() / (str(n) if args.width is None else f"{n}_w{args.width}")
        wall = run_workflow(wd, n, args.cores, args.width)
        for label, dataset, bench in STAGES:
            if dataset is None:
                found = sorted((wd / "benchmarks").glob("generate_synthetic*/**/00.tsv"))
                secs, rss = read_benchmark(found[0])
            else:
                secs, rss = read_benchmark(wd / "benchmarks" / dataset / "00" / bench)
            row = dict(frames=n, stage=label, s=secs, per_frame=secs / n, rss=rss, wall=wall)
            if label.startswith("weak poses"):
                row.update(weak_pose_figures(wd / "results" / dataset / "00" / "weak_poses_eval.json"))
            rows.append(row)
    first = {r["stage"]: r["per_frame"] for r in rows if r["frames"] == rows[0]["frames"]}
    print(
        "| frames | stage | s | ms / frame | ratio to the shortest | peak MB | constant velocity | ATE / path "
        "| keyframes | observations | t_rel % | fallbacks |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        r["ratio"] = r["per_frame"] / first[r["stage"]]
        extra = "| - | - | - | - | - | - |"
        if "cv_share" in r:
            t_rel = f"{r['t_rel']:.2f}" if r["t_rel"] is not None else "-"
            extra = (
                f"| {100 * r['cv_share']:.1f} % | {100 * r['ate_share']:.2f} % of {r['path_m']:.0f} m "
                f"| {r['keyframes'] if r['keyframes'] is not None else '-'} "
                f"| {r['observations'] if r['observations'] is not None else '-'} | {t_rel} | {r['fallbacks'] or '-'} |"
            )
        print(
            f"| {r['frames']} | {r['stage']} | {r['s']:.1f} | {1000 * r['per_frame']:.1f} | {r['ratio']:.2f}x "
            f"| {r['rss']:.0f} {extra}"
        )
    longest = [r for r in rows if r["frames"] == rows[-1]["frames"]]
    checks = [
        (f"per-frame time within {MAX_RATIO}x of the shortest run's", all(r["ratio"] <= MAX_RATIO for r in longest)),
        (f"peak memory at most {MAX_MEMORY_MB / 1000:.0f} GB", all(r["rss"] <= MAX_MEMORY_MB for r in rows)),
        (
            f"at most {100 * MAX_CV_SHARE:.0f} % constant velocity",
            all(r["cv_share"] <= MAX_CV_SHARE for r in rows if "cv_share" in r),
        ),
        (
            f"ATE at most {100 * MAX_ATE_SHARE:.0f} % of the path",
            all(r["ate_share"] <= MAX_ATE_SHARE for r in rows if "cv_share" in r),
        ),
    ]
    print()
    for what, ok in checks:
        print(f"- {what}: {'met' if ok else 'NOT met'}")
    walls = ", ".join(f"{r['frames']}: {r['wall']:.0f} s" for r in rows[:: len(STAGES)])
    print(f"- workflow wall time per length: {walls}")
    return 0 if all(ok for _, ok in checks) else 1


if __name__ == "__main__":
    raise SystemExit(main())
