"""Learning curve of one training setting: depth and pose metrics on validation sequences against steps.

Every choice of a training setting is made on validation sequences: the tool reads each scored cache's dataset and
sequence and refuses one that the manifest (``--manifest``) puts in a test split; test sequences are scored once,
by the workflow, after the choice.

Trains in stages (the trainer resumes exactly from its checkpoint; with ``lr_schedule: step`` each stage has its
own drop, so compare settings at one stage count), and after each stage predicts every scored sequence and
evaluates it with the workflow's own metrics (``train.evaluation.evaluate``): Abs Rel and delta < 1.25 (median
scaling, cap 80 m, full frame), the border / interior Abs Rel, snippet ATE over the cache's snippets and over every
window, and the full trajectory's median error after Sim(3); the rotations against the turns; and where the snippet
ATE comes from (``error_sources``: the ATE of the true motions with only the rotation, only the translation
direction or only the lengths taken from the prediction, and the median direction error in degrees; and that
error's azimuth and elevation, each as a bias and a correlation with the truth: ``direction_stats``); where the
full trajectory's median comes from, by the same three parts, and its step lengths' correlation with the true
ones (``train.evaluation.evaluate.full_error_sources``). Prints one
row per scored sequence and stage and, for several, their mean; the references first (constant depth with
constant forward motion, the mean-odometry floor, the untrained networks). Writes ``curve.json`` and
``curve.png`` (the mean) in --out. ``--score-only`` scores a finished run's ``weights.pt`` (a training
sequence too: how well the networks fit what they trained on) and writes ``score.json`` beside it.
``--whole-runs`` gathers the ``score.json`` of whole runs (each its own step schedule) into one curve per
setting against steps, the seeds' mean and each seed, with the floors: ``steps.json`` and ``steps.png`` in --out.

    python bench/learning_curve.py --out results/bench/curve --steps 100 200 300 \\
        --train-caches results/synthetic/0{0,1,2,3}/train_cache.h5 --score-caches results/synthetic/0{4,5}/train_cache.h5 \\
        -- --config train/configs/cpu_small.yaml --variant pairwise_matching
    python bench/learning_curve.py --out results/bench/steps --whole-runs results/bench/runs/*/
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from preprocess.utils.errors import DataError, cli_entry
from preprocess.utils.outputs import atomic_output, write_text_atomic
from train.evaluation.evaluate import (
    evaluate_predictions,
    load_cache_arrays,
    mean_odometry,
    snippet_ate,
    snippet_poses_from_predictions,
    straight_line_full,
    window_ate,
)
from train.evaluation.infer import predict
from train.model import DepthPoseModel
from train.options import Options, parse_options
from train.trainer import load_model, resolve_precision, train

MOVING_UNITS = 0.1  # a source whose true step is shorter has no translation direction to score


def ground_truth_motions(snippets: np.ndarray, gt_abs: np.ndarray) -> np.ndarray:
    """(S, L - 1, 4, 4) true target-to-source motions of each snippet's sources, in the predictions' order."""
    mid = snippets.shape[1] // 2
    out = np.zeros((len(snippets), snippets.shape[1] - 1, 4, 4))
    for i, idx in enumerate(snippets):
        for k, j in enumerate([j for j in range(len(idx)) if j != mid]):
            out[i, k] = np.linalg.inv(gt_abs[idx[j]]) @ gt_abs[idx[mid]]
    return out


def rotation_stats(pred: dict, gt_abs: np.ndarray) -> dict:
    """Median rotation angle (deg) of the predicted and ground-truth target-to-source motions, and of their
    difference, and the correlation of predicted and true yaw over the snippets, within each source slot and
    averaged over the slots: whether the pose network follows the turns. (Pooled over the slots, the
    correlation only measures a per-slot offset: the freshly initialised networks score -0.67 on 03 that way,
    because the true yaw of the t-1 and t+1 sources have opposite signs on a sequence that turns one way.)"""
    from preprocess.geometry.two_view import rotation_angle_deg

    if "poses" not in pred:
        return {}
    pa, ga, err, py, gy = [], [], [], {}, {}
    for P, Gs in zip(pred["poses"], ground_truth_motions(pred["snippets"], gt_abs)):
        for k, G in enumerate(Gs):
            pa.append(rotation_angle_deg(P[k][:3, :3]))
            ga.append(rotation_angle_deg(G[:3, :3]))
            err.append(rotation_angle_deg(P[k][:3, :3] @ G[:3, :3].T))
            py.setdefault(k, []).append(float(yaw_deg(P[k][:3, :3])))
            gy.setdefault(k, []).append(float(yaw_deg(G[:3, :3])))
    corr = [np.corrcoef(py[k], gy[k])[0, 1] if np.std(py[k]) > 0 else 0.0 for k in py]
    slope = [np.polyfit(gy[k], py[k], 1)[0] for k in py]  # 1: the turns at their true size, 0: none
    return dict(
        rot_pred=float(np.median(pa)),
        rot_gt=float(np.median(ga)),
        rot_err=float(np.median(err)),
        yaw_corr=float(np.mean(corr)),
        yaw_slope=float(np.mean(slope)),
    )


def error_sources(pred: dict, gt_abs: np.ndarray) -> dict:
    """Where the snippet ATE comes from: the snippet ATE (m) of the true motions with one part replaced by the
    prediction's (its rotation; its translation direction at the true length; its translation length along
    the true direction), and the median angle (deg) between the predicted and true translation directions
    over the sources that move more than 0.1 unit. A part whose ATE is near the prediction's own is its error."""
    if "poses" not in pred:
        return {}
    P, sn = pred["poses"], pred["snippets"]
    G = ground_truth_motions(sn, gt_abs)
    tp, tg = P[..., :3, 3], G[..., :3, 3]
    lp, lg = np.linalg.norm(tp, axis=-1, keepdims=True), np.linalg.norm(tg, axis=-1, keepdims=True)
    up, ug = tp / np.maximum(lp, 1e-12), tg / np.maximum(lg, 1e-12)

    def ate(Q):
        return snippet_ate(snippet_poses_from_predictions(Q), gt_abs, sn)["mean"]

    rot, direction, length = G.copy(), G.copy(), G.copy()
    rot[..., :3, :3] = P[..., :3, :3]
    direction[..., :3, 3] = up * lg
    length[..., :3, 3] = ug * lp
    moving = lg[..., 0] > MOVING_UNITS
    angle = np.degrees(np.arccos(np.clip((up * ug).sum(-1), -1.0, 1.0)))
    return dict(
        ate_rot=ate(rot),
        ate_dir=ate(direction),
        ate_len=ate(length),
        dir_err=float(np.median(angle[moving])) if moving.any() else None,
    )


def direction_stats(pred: dict, gt_abs: np.ndarray) -> dict:
    """The translation direction's error split into azimuth (about the camera's y axis: left / right) and elevation
    (about its x axis: up / down), degrees, over the sources that move more than 0.1 unit, each direction taken
    along the motion (forward, for the sources before and after the target alike): the mean signed error
    (predicted minus true: a bias) and the correlation of predicted with true angles (1: the network follows the
    changes of the direction from window to window; 0: it predicts their mean, or noise). And ``az_yaw_slope``,
    the least-squares slope of the azimuth error against the true yaw of the same step, both taken along the
    motion (deg per deg): 0 where the direction's error does not depend on the turn; a network that explains
    part of each turn by a sideways translation (the rotation-translation ambiguity) has a slope far from 0."""
    if "poses" not in pred:
        return {}
    G = ground_truth_motions(pred["snippets"], gt_abs)
    tp, tg = pred["poses"][..., :3, 3], G[..., :3, 3]
    forward = np.where(tg[..., 2:3] < 0, -1.0, 1.0)
    tp, tg = tp * forward, tg * forward
    moving = np.linalg.norm(tg, axis=-1) > MOVING_UNITS
    if moving.sum() < 2:
        return {}
    out, error = {}, {}
    for name, axis in (("az", 0), ("el", 1)):
        p = np.degrees(np.arctan2(tp[..., axis], tp[..., 2]))[moving]
        g = np.degrees(np.arctan2(tg[..., axis], tg[..., 2]))[moving]
        error[name] = p - g
        out[f"{name}_bias"] = float(np.mean(p - g))
        out[f"{name}_corr"] = float(np.corrcoef(p, g)[0, 1]) if np.std(p) > 0 and np.std(g) > 0 else 0.0
    # the yaw of a backward motion (forward -1) is minus its step's: taken along the motion, as the azimuth
    yaw = (yaw_deg(G[..., :3, :3]) * forward[..., 0])[moving]
    out["az_yaw_slope"] = float(np.polyfit(yaw, error["az"], 1)[0]) if np.std(yaw) > 0 else 0.0
    return out


def yaw_deg(R: np.ndarray) -> np.ndarray:
    """Rotation about the camera's y axis (down), degrees, of each rotation R (..., 3, 3): the turn of a driving
    camera."""
    return np.degrees(np.arctan2(R[..., 0, 2], R[..., 2, 2]))


def constant_forward_snippets(snippets: np.ndarray) -> np.ndarray:
    """(S, L, 4, 4) snippet poses of a camera driving one unit per frame along its own axis, never rotating:
    the pose reference row ("constant": constant depth and constant forward motion)."""
    S, L = snippets.shape
    out = np.tile(np.eye(4), (S, L, 1, 1))
    out[:, :, 2, 3] = np.arange(L)
    return out


def row(name, scored, steps, seconds, m, rot=None):
    d, b = m.get("depth", {}), m.get("depth_border", {})
    sn, full = m.get("snippet_ate", {}), m.get("full_trajectory", {})
    every = m.get("snippet_ate_all", {})
    return dict(
        name=name,
        scored=scored,
        steps=steps,
        seconds=seconds,
        abs_rel=d.get("abs_rel"),
        a1=d.get("a1"),
        border=b.get("border_abs_rel"),
        interior=b.get("interior_abs_rel"),
        snippet_ate=sn.get("mean"),
        ate_all=every.get("mean"),
        full_median=full.get("median"),
        **full_parts(m.get("full_trajectory_sources", {})),
        **(rot or {}),
    )


def full_parts(sources: dict) -> dict:
    """The full median's sources (``evaluate.full_error_sources``) under the row's keys; empty for a reference."""
    if not sources:
        return {}
    keys = dict(rotation="full_rot", direction="full_dir", length="full_len", length_correlation="len_corr")
    return {key: sources.get(name) for name, key in keys.items()}


def fmt(r):
    cells = [f"{r['name']:>12}", f"{r['scored']:>12}", f"{r['steps']:>6}", f"{r['seconds']:>7.0f}"]
    for k in MEAN_KEYS + PART_KEYS:
        v = r.get(k)
        cells.append(f"{v:>10.4f}" if v is not None else f"{'-':>10}")
    return " ".join(cells)


def refuse_test_sequence(cache: Path, manifest_path: Path) -> str:
    """``dataset/sequence`` of a training cache; a DataError (exit 2) where the manifest holds it in a test
    split: a learning curve chooses settings, which must never see a test sequence."""
    from preprocess.data.manifest import load_manifest, sequence_splits
    from preprocess.utils import h5io
    from preprocess.utils.errors import DataError

    with h5io.open_cache(cache, "train_cache") as f:
        dataset, sequence = str(f.attrs["dataset"]), str(f.attrs["sequence"])
    manifest = load_manifest(manifest_path)
    if dataset not in manifest["datasets"]:
        raise DataError(cache, f"dataset {dataset!r} is not in {manifest_path}: cannot tell its split")
    splits = sequence_splits(manifest, dataset, sequence)
    if "test" in splits:
        raise DataError(
            cache, f"{dataset}/{sequence} is a test sequence of {manifest_path}: score a validation sequence"
        )
    return f"{dataset}/{sequence}"


COLUMNS = (
    ("what", 12),
    ("scored", 12),
    ("steps", 6),
    ("seconds", 7),
    ("abs_rel", 10),
    ("d<1.25", 10),
    ("border", 10),
    ("interior", 10),
    ("snippetATE", 10),
    ("ATE_every", 10),
    ("full_med_m", 10),
    ("rot_deg", 10),
    ("rot_err_deg", 10),
    ("yaw_corr", 10),
    ("yaw_slope", 10),
    ("ATE_R_only", 10),
    ("ATE_dir", 10),
    ("ATE_len", 10),
    ("dir_err_deg", 10),
    ("az_bias_deg", 10),
    ("az_corr", 10),
    ("az_yaw_slp", 10),
    ("el_bias_deg", 10),
    ("el_corr", 10),
    ("full_R_only", 11),
    ("full_dir", 10),
    ("full_len", 10),
    ("len_corr", 10),
)
MEAN_KEYS = ("abs_rel", "a1", "border", "interior", "snippet_ate", "ate_all", "full_median")
# rotation_stats, error_sources, direction_stats and the full median's sources, in the order of COLUMNS after
# MEAN_KEYS
PART_KEYS = (
    *("rot_pred", "rot_err", "yaw_corr", "yaw_slope", "ate_rot", "ate_dir", "ate_len", "dir_err"),
    *("az_bias", "az_corr", "az_yaw_slope", "el_bias", "el_corr"),
    *("full_rot", "full_dir", "full_len", "len_corr"),
)


def mean_row(rows: list[dict]) -> dict:
    """The mean over the scored sequences of one stage's rows (the figure a choice is made on)."""
    out = dict(rows[0], scored="mean")
    for k in MEAN_KEYS + PART_KEYS:
        vals = [r.get(k) for r in rows]
        out[k] = float(np.mean(vals)) if all(v is not None for v in vals) else None
    return out


@cli_entry
def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    own, _, rest = (argv[: argv.index("--")], None, argv[argv.index("--") + 1 :]) if "--" in argv else (argv, None, [])
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True, help="folder of the run, curve.json and curve.png")
    p.add_argument("--steps", type=int, nargs="+", help="evaluate after these step counts")
    p.add_argument("--train-caches", nargs="+", help="train_cache.h5 files to train on")
    p.add_argument("--val-caches", nargs="*", default=[], help="train_cache.h5 files to validate on")
    p.add_argument(
        "--score-caches",
        type=Path,
        nargs="+",
        help="train_cache.h5 of the validation sequences scored at each stage (each, and their mean)",
    )
    p.add_argument(
        "--manifest",
        type=Path,
        default=Path("data_manifest.yaml"),
        help="manifest whose splits no scored cache may be a test of",
    )
    p.add_argument(
        "--mirror",
        action="store_true",
        help="score each sequence also mirrored left to right (its turns the other way; infer.predict's mirror): "
        "the mean is then over both. Fair only for a camera that looks along the direction of travel (a mount "
        "angle is mirrored too)",
    )
    p.add_argument("--plot-only", action="store_true", help="redraw curve.png from --out's curve.json, no training")
    p.add_argument(
        "--score-only",
        action="store_true",
        help="score --out's weights.pt on --score-caches (a finished run, no training; prints, writes score.json)",
    )
    p.add_argument(
        "--whole-runs",
        type=Path,
        nargs="+",
        help="run folders scored by --score-only: their curve against steps (steps.json, steps.png in --out)",
    )
    a = p.parse_args(own)
    if a.whole_runs:
        try:
            curve = whole_run_curve([read_score(r) for r in a.whole_runs])
        except ValueError as err:
            p.error(str(err))
        for line in whole_run_table(curve):
            print(line)
        write_text_atomic(a.out / "steps.json", json.dumps(curve, indent=1) + "\n")
        plot_whole_runs(curve, a.out / "steps.png")
        return
    if a.plot_only:
        curve = json.loads((a.out / "curve.json").read_text())
        plot(curve["rows"], curve["scored"], a.out / "curve.png")
        return
    if a.score_only and not a.score_caches:
        p.error("--score-only needs --score-caches")
    if not a.score_only and not (a.steps and a.train_caches and a.score_caches):
        p.error("--steps, --train-caches and --score-caches are required (unless --plot-only or --score-only)")
    scored = [refuse_test_sequence(c, a.manifest) for c in a.score_caches]
    gts = [load_cache_arrays(c) for c in a.score_caches]
    rows = []

    def show(r):
        rows.append(r)
        print(fmt(r), flush=True)

    print(" ".join(f"{h:>{w}}" for h, w in COLUMNS), flush=True)
    for name, gt in zip(scored, gts):
        # a constant depth where the cache has ground-truth depth (KITTI odometry has none)
        const = evaluate_predictions(dict(depth=np.ones_like(gt["gt_depth"])), gt) if "gt_depth" in gt else {}
        const["snippet_ate"] = snippet_ate(constant_forward_snippets(gt["snippets"]), gt["gt_poses"], gt["snippets"])
        show(row("constant", name, 0, 0.0, const))
        # SfMLearner's mean-odometry floor over every window (the report's row): the floor the pose must beat
        floor = window_ate(mean_odometry(gt["gt_poses"]), gt["gt_poses"], gt["snippets"].shape[1])
        # its full trajectory is a straight line at constant speed: the straight line's error, the other floor
        show(
            row(
                "mean_odom",
                name,
                0,
                0.0,
                dict(snippet_ate_all=floor, full_trajectory=straight_line_full(gt["gt_poses"])),
            )
        )
    if len(scored) > 1:
        show(mean_row([r for r in rows if r["name"] == "mean_odom"]))

    def score(model, name, steps, seconds):
        stage = []
        for label, cache, gt in zip(scored, a.score_caches, gts):
            for mirror in (False, True) if a.mirror else (False,):
                pred = predict(model, cache, mirror=mirror)
                metrics = evaluate_predictions(pred, gt)
                parts = rotation_stats(pred, gt["gt_poses"]) | error_sources(pred, gt["gt_poses"])
                parts |= direction_stats(pred, gt["gt_poses"])
                stage.append(row(name, label + (" mirrored" if mirror else ""), steps, seconds, metrics, parts))
                show(stage[-1])
        if len(stage) > 1:
            show(mean_row(stage))

    if a.score_only:
        model = load_model(a.out / "weights.pt")
        model.precision = resolve_precision(model.opts.precision, torch.device("cpu"))
        score(model, "trained", int(model.opts.max_steps), 0.0)
        o = model.opts
        run = dict(variant=o.variant, seed=int(o.seed), steps=int(o.max_steps), options=o.to_dict())
        write_text_atomic(a.out / "score.json", json.dumps(dict(run, scored=scored, rows=rows), indent=1) + "\n")
        return
    t0 = time.perf_counter()
    for k, steps in enumerate(sorted(a.steps)):
        opts = parse_options(
            rest
            + ["--train-caches", *a.train_caches, "--out-dir", str(a.out), "--max-steps", str(steps)]
            + (["--val-caches", *a.val_caches] if a.val_caches else [])
        )
        if k == 0:
            torch.manual_seed(opts.seed)
            untrained = DepthPoseModel(opts, 2).eval()
            untrained.precision = resolve_precision(opts.precision, torch.device("cpu"))
            score(untrained, "untrained", 0, 0.0)
        train(opts, log=lambda m: None)
        model = load_model(a.out / "weights.pt")
        model.precision = resolve_precision(opts.precision, torch.device("cpu"))
        score(model, "trained", steps, time.perf_counter() - t0)
    (a.out / "curve.json").write_text(json.dumps(dict(options=rest, scored=scored, rows=rows), indent=1) + "\n")
    plot(rows, scored, a.out / "curve.png")


def summary_label(scored: list[str]) -> str:
    """The ``scored`` name of the rows a curve is drawn from: the one sequence, or the mean over several."""
    return scored[0] if len(scored) == 1 else "mean"


def read_score(run: Path) -> dict:
    """A run folder's score.json (``--score-only``); a DataError naming the file if it is missing or not one."""
    path = Path(run) / "score.json"
    try:
        score = json.loads(path.read_text())
    except FileNotFoundError:
        raise DataError(
            path, "no score.json: score the run first (--score-only --out RUN --score-caches ...)"
        ) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DataError(path, f"not a score.json: {err}") from None
    if not isinstance(score, dict) or not {"variant", "seed", "steps", "scored", "rows"} <= set(score):
        raise DataError(path, "not a score.json: it needs variant, seed, steps, scored and rows")
    return score


CURVE_KEYS = ("abs_rel", "ate_all", "full_median", "yaw_slope")
# options that do not make a run another setting: what a curve varies (seed, steps) and how a run was carried out
NOT_SETTING = {"seed", "max_steps", "out_dir", "threads", "num_workers", "log_every", "val_every", "checkpoint_every"}


def setting_labels(scores: list[dict]) -> list[str]:
    """Each run's setting: its variant, and where runs of one variant differ in an option other than
    NOT_SETTING's, those options (``baseline_mask, pose_rotation_scale=0.01``), so that no curve mixes settings."""

    # an option a run's options do not hold was added after it, at a default that keeps the old computation
    defaults = {f.name: f.default for f in dataclasses.fields(Options) if f.default is not dataclasses.MISSING}
    settings = [
        {k: v for k, v in (defaults | (s.get("options") or {})).items() if k not in NOT_SETTING} for s in scores
    ]
    labels = []
    for s, mine in zip(scores, settings):
        others = [o for t, o in zip(scores, settings) if t["variant"] == s["variant"]]
        differ = sorted(k for k in mine if any(o.get(k) != mine[k] for o in others))
        labels.append(", ".join([s["variant"], *(f"{k}={option_text(mine[k])}" for k in differ)]))
    return labels


def option_text(value) -> str:
    """An option's value in a curve's name: a list of cache files as their folders (``00+01+08``), else as is."""
    if isinstance(value, list) and value and all(isinstance(v, str) and v.endswith(".h5") for v in value):
        return "+".join(Path(v).parent.name for v in value)
    return str(value)


def whole_run_curve(scores: list[dict]) -> dict:
    """Whole runs grouped by setting (``setting_labels``) and steps: per (setting, steps) the seeds and each metric's per-seed values
    and mean (each seed's figure is the mean over the scored sequences), with the floors (constant depth's Abs
    Rel, the mean-odometry snippet ATE, the straight line's full median). Every run must score the same
    sequences; two runs of one setting, steps and seed are refused (a run scored twice)."""
    if not scores:
        raise ValueError("no runs")
    scored = scores[0]["scored"]
    if any(s["scored"] != scored for s in scores):
        raise ValueError(f"the runs scored different sequences: {sorted({tuple(s['scored']) for s in scores})}")
    label = summary_label(scored)

    def pick(score, name):
        rows = [r for r in score["rows"] if r["name"] == name and r["scored"] == label]
        if len(rows) != 1:
            raise ValueError(f"{score['variant']} seed {score['seed']}: {len(rows)} {name!r} rows for {label!r}")
        return rows[0]

    def floor(name, key):
        refs = [r[key] for r in scores[0]["rows"] if r["name"] == name and r["scored"] in scored]
        return float(np.mean(refs)) if refs and all(v is not None for v in refs) else None

    groups: dict = {}
    for s, setting in zip(scores, setting_labels(scores)):
        g = groups.setdefault((setting, int(s["steps"])), dict(seeds=[], **{k: [] for k in CURVE_KEYS}))
        if s["seed"] in g["seeds"]:
            raise ValueError(f"{setting} at {s['steps']} steps: seed {s['seed']} given twice")
        g["seeds"].append(s["seed"])
        trained = pick(s, "trained")
        for k in CURVE_KEYS:
            g[k].append(trained.get(k))
    points = []
    for (setting, steps), g in sorted(groups.items()):
        mean = {k: float(np.mean(g[k])) if all(v is not None for v in g[k]) else None for k in CURVE_KEYS}
        points.append(
            dict(setting=setting, steps=steps, seeds=g["seeds"], runs={k: g[k] for k in CURVE_KEYS}, mean=mean)
        )
    floors = dict(
        constant_depth=floor("constant", "abs_rel"),
        mean_odometry=floor("mean_odom", "ate_all"),
        straight_line=floor("mean_odom", "full_median"),
    )
    return dict(scored=scored, floors=floors, points=points)


def whole_run_table(curve: dict) -> list[str]:
    """The curve as a markdown table: per setting and steps the seeds, and the seeds' means, each pose figure as
    a multiple of its floor."""
    f = curve["floors"]

    def x(v, ref, digits):
        return f"{v:.{digits}f} ({v / ref:.2f}x)" if v is not None and ref else "-"

    lines = [
        f"scored: {', '.join(curve['scored'])}; floors: constant depth Abs Rel {f['constant_depth']:.3f}, mean "
        f"odometry {f['mean_odometry']:.4f} m, straight line full median {f['straight_line']:.2f} m",
        "| setting | steps | seeds | Abs Rel | snippet ATE, every window (m, x floor) | full median (m, x straight line) "
        "| yaw slope |",
        "|---|---|---|---|---|---|---|",
    ]
    for p in curve["points"]:
        m = p["mean"]
        yaw = f"{m['yaw_slope']:.2f}" if m["yaw_slope"] is not None else "-"
        lines.append(
            f"| {p['setting']} | {p['steps']} | {', '.join(map(str, p['seeds']))} | {m['abs_rel']:.3f} | "
            f"{x(m['ate_all'], f['mean_odometry'], 4)} | {x(m['full_median'], f['straight_line'], 2)} | {yaw} |"
        )
    return lines


def plot_whole_runs(curve: dict, path: Path) -> None:
    """steps.png: Abs Rel, snippet ATE over every window and the full median against steps, one line per setting
    through the seeds' means and each seed a dot; the floors and the targets (half the mean-odometry floor, half
    the straight line) as horizontal lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = curve["floors"]
    settings = sorted({p["setting"] for p in curve["points"]})
    legend_in = 0.17 * len(settings) + 0.15  # inches under the panels for the settings' legend
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.2 + legend_in))
    panels = (
        ("abs_rel", "Abs Rel", ((f["constant_depth"], "k--", "constant depth"),)),
        (
            "ate_all",
            "snippet ATE over every window, m",
            ((f["mean_odometry"], "k-.", "mean odometry"), (f["mean_odometry"] / 2, "k:", "half of it")),
        ),
        (
            "full_median",
            "full trajectory median, m",
            ((f["straight_line"], "k-.", "straight line"), (f["straight_line"] / 2, "k:", "half of it")),
        ),
    )
    setting_lines = []
    for axis, (key, title, refs) in zip(ax, panels):
        for i, setting in enumerate(settings):
            pts = [p for p in curve["points"] if p["setting"] == setting and p["mean"][key] is not None]
            colour = f"C{i}"
            (line,) = axis.plot([p["steps"] for p in pts], [p["mean"][key] for p in pts], "o-", color=colour)
            if axis is ax[0]:
                setting_lines.append(line)
            for p in pts:
                axis.plot([p["steps"]] * len(p["runs"][key]), p["runs"][key], ".", color=colour, alpha=0.5)
        for value, style, name in refs:
            if value is not None:
                axis.axhline(value, color=style[0], linestyle=style[1:], label=name)
        axis.set_title(f"{title} ({', '.join(curve['scored'])})", fontsize=8)
        axis.set_xlabel("steps (each point whole runs)")
        axis.legend(fontsize=6)  # the floors; the settings share one legend under the panels
    fig.legend(setting_lines, settings, loc="lower center", fontsize=7, ncol=1, frameon=False)
    fig.tight_layout(rect=(0, legend_in / (3.2 + legend_in), 1, 1))
    with atomic_output(path, ".png") as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)


def plot(rows: list[dict], scored: list[str], path: Path) -> None:
    """curve.png: Abs Rel, snippet ATE over every window and the full trajectory's median against steps (the
    mean over the scored sequences where several), with the references; the pose panels on a log scale, the
    ATE panel with the mean-odometry floor and half of it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    label = summary_label(scored)
    tr = [r for r in rows if r["name"] == "trained" and r["scored"] == label]
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.2))
    for axis, key, title in (
        (ax[0], "abs_rel", f"Abs Rel ({', '.join(scored)})"),
        (ax[1], "ate_all", "snippet ATE over every window, m"),
        (ax[2], "full_median", "full trajectory median, m"),
    ):
        axis.plot([r["steps"] for r in tr], [r[key] for r in tr], "o-", label="trained")
        for ref, style in (("mean_odom", "g-."), ("constant", "k--"), ("untrained", "r:")):
            refs = [r[key] for r in rows if r["name"] == ref and r.get(key) is not None and r["scored"] != "mean"]
            if refs:
                axis.axhline(float(np.mean(refs)), color=style[0], linestyle=style[1:], label=ref)
            if refs and ref == "mean_odom" and key == "ate_all":
                axis.axhline(float(np.mean(refs)) / 2, color="g", linestyle=":", label="half the floor")
        if key != "abs_rel":
            axis.set_yscale("log")
        axis.set_title(title, fontsize=9)
        axis.set_xlabel("steps")
        axis.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)


if __name__ == "__main__":
    main()
