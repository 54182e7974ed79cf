"""The report: the paper's Tables I-III regenerated from the metrics files, with the trajectory and depth figures.

Every number is read from the evaluation JSON files (``results/train/{dataset}/{run}/eval/{sequence}.json``),
the weak-pose trajectories and the training runs' saved options; nothing is typed by hand. Each row says the
dataset, the split and sequences, the protocol, the steps trained and the device. Beside the networks stand
the references they must beat, each named by what it is: a constant depth per image (median-scaled), the
networks as training starts (freshly initialised with the run's options and seed), the weak poses, the
ground-truth poses (zero error: the protocols' sanity row) and a straight line at constant speed.

With ``--ablation`` the runs are also grouped over seeds (the run name without its ``@seed=N`` part): mean ±
std over seeds, and the paper's claims checked on these numbers.

This module reads the files and assembles the Markdown; the tables are in ``report_tables.py``, the seed
statistics and claims in ``report_claims.py``, the figures in ``report_figures.py`` and the reference
trajectories (mean odometry, straight line, ...) in ``evaluate.py``.

    python -m train.evaluation.report --out results/report.md --runs RUN_DIR [RUN_DIR ...] --caches CACHE [...] \
        --weak WEAK_TXT [...] [--external NAME=KITTI_FILE ...] [--ablation]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

import torch

from preprocess.utils.errors import DataError, cli_entry
from preprocess.utils.h5io import open_cache
from preprocess.utils.outputs import write_text_atomic

from ..options import VARIANTS
from .evaluate import load_predictions
from .report_claims import claims_section, seed_tables, selection_section
from .report_figures import depth_figure, placeholder_figure, trajectory_figure
from .report_tables import (
    CONSTANT_DEPTH,
    INITIAL,
    TABLE1_KEY,
    TABLE2_KEYS,
    border_table,
    datasets_without,
    depth_table,
    full_sources_table,
    pose_rows,
    run_info,
    seq_key,
    split_depth_table,
    weak_label,
)


def build(
    out: Path,
    run_dirs,
    caches,
    weak_files,
    external,
    title="Report",
    default_run=None,
    ablation=False,
    blocks=None,
    choices=(),
) -> str:
    runs = []
    evals, preds, split_evals = {}, {}, {}
    for d in map(Path, run_dirs):
        info = run_info(d)
        info["path"] = str(d)
        runs.append(info)
        ds = info["dataset"]
        evals[str(d)] = {f"{ds}/{p.stem}": read_json(p) for p in sorted((d / "eval").glob("*.json"))}
        split_evals[str(d)] = {p.stem: read_json(p) for p in sorted((d / "split_eval").glob("*.json"))}
        for p in sorted((d / "predictions").glob("*.npz")):
            preds[(str(d), f"{ds}/{p.stem}")] = load_predictions(p)
    cache_by_seq = {seq_key(c): Path(c) for c in caches}
    gt_by_seq, snippets_by_seq = {}, {}
    for seq, c in cache_by_seq.items():
        with open_cache(c, "train_cache") as f:
            if "gt_poses" in f:
                gt_by_seq[seq] = f["gt_poses"][()]
                snippets_by_seq[seq] = f["snippets"][()]
    weak = [(weak_label(Path(w)), Path(w)) for w in weak_files]
    ext = {k: Path(v) for k, v in external.items()}
    out.parent.mkdir(parents=True, exist_ok=True)
    traj_path, depth_path = out.with_name(out.stem + "_trajectories.png"), out.with_name(out.stem + "_depth.png")
    traj_png = trajectory_figure(runs, preds, weak, gt_by_seq, traj_path)
    if traj_png is None:
        placeholder_figure(traj_path, "No trajectory figure: no test sequence with ground-truth poses.")
    main_run = next((r for r in runs if r["run"] == default_run), runs[0] if runs else None)
    depth_png = depth_figure(main_run, preds, cache_by_seq, depth_path) if runs else None
    if depth_png is None:
        placeholder_figure(depth_path, "No depth figure: no predictions on a cached test sequence.")
    machine = f"{platform.machine()}, {os.cpu_count()} CPU cores, torch {torch.__version__}"
    lines = [
        f"# {title}",
        "",
        f"Generated from the metrics files by `train/evaluation/report.py` on {machine}. Training "
        "device per row. The embedded dataset is synthetic and the runs are short CPU runs: these numbers are "
        "not comparable with the paper's KITTI figures (see README). Reference rows: "
        f'"{CONSTANT_DEPTH}" predicts one depth for every pixel (what a depth network must beat); "RUN '
        f'{INITIAL}" are the freshly initialised networks of the run (its options and seed), before any step.',
        "",
    ]
    split_sets = {r["dataset"] for r in runs if split_evals[r["path"]]}
    if split_sets:
        lines += [
            "## Depth on the test split files (KITTI Eigen split)",
            "",
            "The published tables' protocol (`train/evaluation/evaluate_depth_split.py`): "
            + next(ev for r in runs for ev in split_evals[r["path"]].values())["protocol"]
            + ".",
            "",
        ]
        lines += split_depth_table(runs, split_evals) + [""]
    no_depth = [
        d for d in datasets_without(runs, evals, lambda e: "depth" in e.get("trained", {})) if d not in split_sets
    ]
    if runs and not any(evals[r["path"]] for r in runs):
        pass  # every dataset is evaluated on split files only (above): no test sequences
    elif runs and len(no_depth) == len({r["dataset"] for r in runs}):
        lines += [
            "## Tables I-II: depth",
            "",
            f"No ground-truth depth in the test split of {', '.join(no_depth)}: depth is not evaluated.",
            "",
        ]
    else:
        if no_depth:
            lines += [f"No ground-truth depth in the test split of {', '.join(no_depth)}: not in the depth tables.", ""]
        lines += [
            "## Table I: ablation (depth, test split)",
            "",
            "Depth at the ground truth's full resolution, the "
            "prediction's depth resized to it (the authors' kitti_eval/eval_depth.py); Table II adds the other protocols "
            "(the disparity resized: monodepth2's).",
            "",
        ]
        lines += depth_table(runs, evals, TABLE1_KEY) + [""]
        default = [r for r in runs if r["run"] == (default_run or runs[0]["run"])]
        table2 = depth_table(default, evals, TABLE2_KEYS[0])
        for key in TABLE2_KEYS[1:]:
            table2 += depth_table(default, evals, key)[2:]
        lines += ["## Table II: depth", ""] + table2 + [""]
        lines += (
            [
                "Border and interior (Abs Rel of the outer pixels and of the rest, training resolution, the same "
                "median scaling):",
                "",
            ]
            + border_table(runs, evals)
            + [""]
        )
    lines += [
        "## Table III: pose",
        "",
        "Snippet ATE: the field's protocol (3-frame windows, positions relative to the "
        "first frame, one least-squares scale per window; mean ± std). Full: snippet motions averaged and "
        "chained, Sim(3)-aligned to ground truth, translation error. 5-frame windows: the snippet ATE over every "
        "5-frame window of that chained trajectory (SfMLearner's Table III length). KITTI: the devkit's t_rel / "
        "r_rel over 100-800 m segments after the least-squares scale ('-' under 100 m). Every trajectory is scored "
        "over every 3-frame window of the test sequence, and over the cache's snippets only (the windows whose "
        "pairs were verified and whose frames move; in brackets, how many windows the cache dropped): the runs' "
        "full trajectories chain every window's motions. The references: the ground truth itself (zero error: "
        "the protocols' sanity check); the floors a pose network must beat: mean odometry (SfMLearner's row: every "
        "step the mean of the sequence's steps, each in its own first camera, without rotation), zero motion (a camera that never moves), a straight line "
        "at the ground truth's mean speed along its mean direction, never turning (the full trajectory of a pose "
        "network that learned no turns; its Sim(3) alignment is the least-squares line fit of the ground truth), "
        "and a constant forward motion along the camera's own axis with no rotation (straight ahead: under the "
        "per-window scale any step length scores the same; a pose network that learned "
        "nothing but driving forward); and the weak poses.",
        "",
    ]
    no_pose = datasets_without(runs, evals, lambda e: "full_trajectory" in e.get("trained", {}))
    if runs and not any(evals[r["path"]] for r in runs):
        lines += ["No test sequences (the test split files are depth-only): poses are not evaluated.", ""]
    elif no_pose and len(no_pose) == len({r["dataset"] for r in runs}):
        lines += [f"No ground-truth poses in the test split of {', '.join(no_pose)}: poses are not evaluated.", ""]
    else:
        if no_pose:
            lines += [f"No ground-truth poses in the test split of {', '.join(no_pose)}: not in the pose table.", ""]
        lines += pose_rows(runs, evals, weak, ext, gt_by_seq, snippets_by_seq) + [""]
        sources = full_sources_table(runs, evals, gt_by_seq)
        if sources:
            lines += [
                "Where the full trajectory's error comes from: the full median of the ground truth's frame-to-frame "
                "motions with one part taken from the run's chained trajectory (its rotations; its translation "
                "directions at the true step lengths; its step lengths along the true directions). The part whose "
                "median is near the run's own carries its error; the step lengths' correlation with the true ones "
                "says whether the network reads the speed (1: the speed profile is right up to scale).",
                "",
                *sources,
                "",
            ]
    if ablation:
        lines += [
            "## Ablation over seeds",
            "",
            "Runs grouped by name without `@seed=N`: mean ± std over seeds "
            "(std with ddof=1; n seeds). Depth at Table I's protocol, image-weighted over the test sequences; "
            "snippet ATE snippet-weighted; full: the full trajectory's median error, mean over the test "
            "sequences.",
            "",
        ]
        lines += seed_tables(runs, evals) + [""]
        if choices:
            lines += ["## Settings chosen on validation", ""] + selection_section(choices) + [""]
        lines += ["## Claims", ""] + claims_section(runs, evals, blocks) + [""]
    if traj_png:
        lines += [f"![trajectories]({traj_png})", ""]
    if depth_png:
        lines += [f"![depth]({depth_png})", ""]
    text = "\n".join(lines) + "\n"
    write_text_atomic(out, text)
    return text


def read_json(path: Path) -> dict:
    """A metrics JSON file; one that does not parse to an object is a DataError naming it."""
    try:
        d = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as err:
        raise DataError(path, f"not a metrics JSON file ({err})") from None
    if not isinstance(d, dict):
        raise DataError(path, f"not a metrics JSON file (a {type(d).__name__}, not an object)")
    return d


def read_choice(path: Path) -> dict:
    """A choice file of ``choose_setting``; one without the chosen run among its candidates is a DataError."""
    d = read_json(path)
    if not isinstance(d.get("candidates"), list) or d.get("chosen") not in {c.get("run") for c in d["candidates"]}:
        raise DataError(path, "not a choice file of train.evaluation.choose_setting (no chosen candidate)")
    return d


@cli_entry
def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True, help="report .md to write (figures beside it)")
    p.add_argument("--runs", nargs="+", required=True, help="training run folders (results/train/DATASET/RUN)")
    p.add_argument("--caches", nargs="*", default=[], help="train_cache.h5 of the test sequences")
    p.add_argument(
        "--weak",
        nargs="*",
        default=[],
        help="weak_poses.txt of the test sequences (the weak_poses_eval.json beside each names its source)",
    )
    p.add_argument("--external", nargs="*", default=[], help="NAME=KITTI_FILE extra trajectories (e.g. ORB-SLAM2)")
    p.add_argument("--title", default="Report", help="report title")
    p.add_argument("--default-run", help="run of Table II and the depth figure (default: the first of --runs)")
    p.add_argument("--ablation", action="store_true", help="add the runs grouped over seeds and the claims")
    p.add_argument(
        "--block",
        nargs="+",
        action="append",
        default=[],
        metavar="NAME VARIANT=RUN",
        help="an ablation block: its name, then each variant's run name without @seed=N (default: one block of "
        "the plain variant names)",
    )
    p.add_argument("--choices", nargs="*", default=[], type=Path, help="choice files of choose_setting")
    a = p.parse_args(argv)
    blocks = []
    for name, *pairs in a.block:
        bad = [x for x in pairs if "=" not in x or x.split("=", 1)[0] not in VARIANTS]
        if bad or not pairs:
            p.error(f"--block {name}: expected VARIANT=RUN pairs of known variants, got {bad or 'none'}")
        blocks.append(dict(name=name, groups=dict(x.split("=", 1) for x in pairs)))
    bad = [e for e in a.external if "=" not in e or not e.split("=", 1)[0]]
    if bad:
        p.error(f"--external: expected NAME=KITTI_FILE, got {bad[0]!r}")
    ext = dict(e.split("=", 1) for e in a.external)
    choices = [read_choice(c) for c in a.choices]
    build(a.out, a.runs, a.caches, a.weak, ext, a.title, a.default_run, a.ablation, blocks or None, choices)


if __name__ == "__main__":
    main()
