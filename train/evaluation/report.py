"""The report: the paper's Tables I-III regenerated from the metrics files, with the trajectory and depth figures.

Every number is read from the evaluation JSON files (``results/train/{dataset}/{run}/eval/{sequence}.json``),
the weak-pose trajectories and the training runs' saved options; nothing is typed by hand. Each row says the
dataset, the split and sequences, the protocol, the steps trained and the device. Beside the networks stand
the references they must beat, each named by what it is: a constant depth per image (median-scaled), the
networks as training starts (freshly initialised with the run's options and seed), the weak poses, the
ground-truth poses (zero error: the protocols' sanity row) and a straight line at constant speed.

With ``--ablation`` the runs are also grouped over seeds (the run name without its ``@seed=N`` part): mean ±
std over seeds, and the paper's claims checked on these numbers.

    python -m train.evaluation.report --out results/report.md --runs RUN_DIR [RUN_DIR ...] --caches CACHE [...] \
        --weak WEAK_TXT [...] [--external NAME=KITTI_FILE ...] [--ablation]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
from pathlib import Path

import numpy as np
import torch

from preprocess.data.kitti import read_poses_file
from preprocess.utils.errors import DataError, cli_entry
from preprocess.utils.h5io import open_cache
from preprocess.utils.outputs import atomic_output, write_text_atomic

from ..options import VARIANTS
from ..weights_io import load_weights_file
from .evaluate import chain_snippets, kitti_metric, load_predictions, relative_windows, snippet_ate
from .evaluate_trajectory import evaluate as evaluate_traj
from .seed_statistics import verdict, welch_interval

DEPTH_COLS = [
    ("abs_rel", "Abs Rel"),
    ("sq_rel", "Sq Rel"),
    ("rmse", "RMSE"),
    ("rmse_log", "RMSE log"),
    ("a1", "δ<1.25"),
    ("a2", "δ<1.25²"),
    ("a3", "δ<1.25³"),
]


# the protocol of Table I and the ablation: the authors' (kitti_eval/eval_depth.py resizes the predicted depth to
# the ground truth's size); monodepth2's disparity resize is reported beside it in Table II
TABLE1_KEY = ("depth_full_resolution", "depth_resized_cap80")
TABLE2_KEYS = (
    "depth",
    "depth_cap50",
    TABLE1_KEY,
    ("depth_full_resolution", "depth_resized_cap50"),
    ("depth_full_resolution", "disparity_resized_cap80"),
    ("depth_full_resolution", "disparity_resized_cap50"),
)
CONSTANT_DEPTH = "constant depth (median-scaled)"
INITIAL = "(initial networks, as training starts)"


def run_info(run_dir: Path) -> dict:
    """What the report says of a training run: read from its weights.pt (``weights_only``)."""
    path = run_dir / "weights.pt"
    w = load_weights_file(path)
    o = w["options"]
    missing = [k for k in ("seed", "max_steps", "num_layers", "variant") if k not in o]
    if missing:
        raise DataError(path, f"not a weights file of this project (options without {', '.join(missing)})")
    return dict(
        run=run_dir.name,
        group=re.sub(r"@seed=\d+", "", run_dir.name),
        seed=o["seed"],
        dataset=run_dir.parent.name,
        steps=w.get("steps", o["max_steps"]),
        device=w.get("device_name", w.get("device", "?")),
        encoder=f"ResNet-{o['num_layers']}",
        variant=o["variant"],
        has_pose=w.get("pose") is not None,
    )


def seq_key(path) -> str:
    """``dataset/sequence`` of a file under results/{dataset}/{sequence}/."""
    p = Path(path)
    return f"{p.parent.parent.name}/{p.parent.name}"


def _lookup(d: dict, key):
    for k in key if isinstance(key, tuple) else (key,):
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def constant_key(key):
    """Where an evaluation JSON keeps the constant-depth reference of the depth protocol at ``key``: the same
    ground truth and cap (a constant resized is the same constant: both resize protocols share one)."""
    if isinstance(key, tuple):
        return ("constant_depth_full_resolution", "cap" + key[1].rsplit("cap", 1)[1])
    return "constant_depth" + key[len("depth") :]


def mean_depth(ev: dict, which: str, key) -> dict | None:
    """Image-weighted means over the test sequences of the depth metrics at ``key`` (a name or a path of names)
    in ``ev[sequence][which]``, with the first sequence's protocol fields; None where no sequence has them."""
    ms = [m for m in (_lookup(e.get(which), key) for e in ev.values()) if m and m.get("images")]
    if not ms:
        return None
    n = sum(m["images"] for m in ms)
    return dict(ms[0], images=n, **{c: sum(m[c] * m["images"] for m in ms) / n for c, _ in DEPTH_COLS})


def depth_protocol(m: dict) -> str:
    if m.get("resolution") == "native":
        where = "each image's own size" + ("" if m.get("resize") == "constant" else f", {m['resize']} resized")
    elif "resize" in m:
        where = f"full resolution {m['resolution']}, {m['resize']} resized"
    elif "resolution" in m:
        where = f"full resolution {m['resolution']}"
    else:
        where = "training resolution"
    crop = ", Garg crop" if m.get("garg_crop") else ""
    return f"median scaling, cap {m['cap_m']:.0f} m{crop}, {where}, {m['images']} images"


def first_run_per_dataset(runs) -> dict:
    out = {}
    for r in runs:
        out.setdefault(r["dataset"], r)
    return out


def datasets_without(runs, evals, has) -> list[str]:
    """Datasets none of whose test evaluations satisfies ``has`` (e.g. no ground-truth depth), sorted."""
    with_it = {r["dataset"] for r in runs if any(has(e) for e in evals[r["path"]].values())}
    return sorted({r["dataset"] for r in runs} - with_it)


def depth_table(runs, evals, key="depth") -> list[str]:
    """Rows at the protocol ``key`` (a name or a path of names in the evaluation JSON), image-weighted means over
    the test sequences: each run, each run's initial networks, and the constant depth of each dataset."""
    head = (
        "| run | dataset | split (sequences) | protocol | steps | device | "
        + " | ".join(c for _, c in DEPTH_COLS)
        + " |"
    )
    lines = [head, "|" + "---|" * (6 + len(DEPTH_COLS))]

    def row(name, dataset, ev, m, steps, device):
        seqs = ", ".join(k.split("/")[1] for k in ev)
        lines.append(
            f"| {name} | {dataset} | test ({seqs}) | {depth_protocol(m)} | {steps} | {device} | "
            + " | ".join(f"{m[c]:.3f}" for c, _ in DEPTH_COLS)
            + " |"
        )

    for which in ("trained", "untrained"):
        for r in runs:
            ev = evals[r["path"]]
            m = mean_depth(ev, which, key)
            if m is None:
                continue
            if which == "trained":
                row(r["run"], r["dataset"], ev, m, r["steps"], r["device"])
            else:
                row(f"{r['run']} {INITIAL}", r["dataset"], ev, m, 0, "-")
    for dataset, r in first_run_per_dataset(runs).items():
        ev = evals[r["path"]]
        m = mean_depth(ev, "trained", constant_key(key))
        if m is not None:
            row(CONSTANT_DEPTH, dataset, ev, m, "-", "-")
    return lines


def border_table(runs, evals) -> list[str]:
    """Abs Rel of the outer pixels and of the interior of each trained run's depth (training resolution, the
    cap of ``depth``), image-weighted over the test sequences."""
    lines = ["| run | dataset | border width (px) | border Abs Rel | interior Abs Rel |", "|---|---|---|---|---|"]
    for r in runs:
        parts = [
            (e["trained"]["depth_border"], e["trained"]["depth"]["images"])
            for e in evals[r["path"]].values()
            if "depth_border" in e.get("trained", {})
        ]
        if not parts:
            continue
        n = sum(w for _, w in parts)
        border = sum(b["border_abs_rel"] * w for b, w in parts) / n
        interior = sum(b["interior_abs_rel"] * w for b, w in parts) / n
        lines.append(f"| {r['run']} | {r['dataset']} | {parts[0][0]['border_px']} | {border:.3f} | {interior:.3f} |")
    return lines


def split_depth_table(runs, split_evals) -> list[str]:
    """Depth on the test split files (``split_eval/*.json``: the KITTI Eigen split), every protocol: each run,
    its initial networks and the constant depth."""
    lines = [
        "| run | dataset | split (images) | protocol | steps | device | " + " | ".join(c for _, c in DEPTH_COLS) + " |",
        "|" + "---|" * (6 + len(DEPTH_COLS)),
    ]

    def row(name, r, ev, m, steps, device):
        lines.append(
            f"| {name} | {r['dataset']} | {ev['split_name']} ({ev['images']}) | {depth_protocol(m)} | {steps} | "
            f"{device} | " + " | ".join(f"{m[c]:.3f}" for c, _ in DEPTH_COLS) + " |"
        )

    for r in runs:
        for ev in split_evals[r["path"]].values():
            for key, m in ev["trained"].items():
                row(r["run"], r, ev, m, r["steps"], r["device"])
            for key, m in ev["untrained"].items():
                row(f"{r['run']} {INITIAL}", r, ev, m, 0, "-")
    for dataset, r in first_run_per_dataset(runs).items():
        for ev in split_evals[r["path"]].values():
            for m in ev["constant_depth"].values():
                row(CONSTANT_DEPTH, r, ev, m, "-", "-")
    return lines


def weak_label(path: Path) -> str:
    """``weak poses (SOURCE)``: the source of the 3D points (stereo, depth, mono) as weak_poses_eval.json beside
    the trajectory file records it."""
    return f"weak poses ({json.loads(path.with_name('weak_poses_eval.json').read_text())['source']})"


def straight_line(gt: np.ndarray) -> np.ndarray:
    """(N, 4, 4) poses that start at the first ground-truth pose and move, never turning, along the mean of the
    ground truth's frame-to-frame displacements at its mean speed (metres per frame): the trajectory of a pose
    network that learned the forward motion and no turns."""
    steps = np.diff(gt[:, :3, 3], axis=0)
    direction = steps.mean(0) / max(np.linalg.norm(steps.mean(0)), 1e-12)
    speed = np.linalg.norm(steps, axis=1).mean()
    out = np.repeat(gt[:1], len(gt), axis=0)
    out[:, :3, 3] = gt[0, :3, 3] + np.arange(len(gt))[:, None] * speed * direction
    return out


def snippet_ate_of(ev: dict) -> dict:
    """The snippet ATE of one evaluation over every window of the sequence (``snippet_ate_all``), or over the
    cache's snippets where the predictions are of code that scored only those."""
    return ev.get("snippet_ate_all") or ev["snippet_ate"]


def mean_odometry(gt: np.ndarray) -> np.ndarray:
    """SfMLearner's "mean odometry" (Table III): every step the sequence's mean step (the mean of the ground
    truth's relative translations, each in its first camera's frame, so that a sideways or vertical mean motion
    is kept), no rotation; (N, 4, 4) camera-to-world from the first ground-truth pose. Straight ahead along the
    optical axis is ``constant_forward_motion``."""
    rel = np.linalg.inv(gt[:-1]) @ gt[1:]
    step = np.eye(4)
    step[:3, 3] = rel[:, :3, 3].mean(0)
    out = np.repeat(gt[:1], len(gt), axis=0)
    for k in range(1, len(gt)):
        out[k] = out[k - 1] @ step
    return out


def zero_motion(n: int) -> np.ndarray:
    """(n, 4, 4) identity poses: a camera that never moves (its snippet ATE is each window's own extent / L)."""
    return np.tile(np.eye(4), (n, 1, 1))


def zero_motion_full(gt: np.ndarray) -> dict:
    """The full protocol's translation error (metres) of a camera that never moves: every Sim(3) alignment of
    one point puts it somewhere, and the best place is the mean of the ground-truth positions."""
    p = gt[:, :3, 3]
    err = np.linalg.norm(p - p.mean(0), axis=1)
    return dict(median=float(np.median(err)), rmse=float(np.sqrt(np.mean(err**2))))


def kept_windows_ate(gt: np.ndarray, est: np.ndarray, snippets: np.ndarray) -> dict | None:
    """Snippet ATE of a trajectory over the cache's snippets only (the windows the runs' first column scores)."""
    if snippets is None or not len(snippets):
        return None
    return snippet_ate(relative_windows(est, snippets), gt, snippets)


def constant_forward_motion(n: int) -> np.ndarray:
    """(n, 4, 4) camera-to-world poses of a camera that moves one unit along its own optical axis per frame and
    never rotates: what a pose network predicts when it has learned only a constant forward motion. Its snippet
    ATE is the floor a pose network must beat on the snippet protocol (each window fits its own scale, and the
    motion is expressed in the window's first camera); its full trajectory is a straight line."""
    out = np.tile(np.eye(4), (n, 1, 1))
    out[:, 2, 3] = np.arange(n)
    return out


def straight_line_full(gt: np.ndarray) -> dict:
    """The full protocol's translation error (metres) of any straight line at constant speed, ``straight_line``'s
    included: its Sim(3) alignment maps frame k to t + k u for any vector u, so the best alignment is the least-
    squares fit of the ground-truth positions by t + k u (Umeyama's solution is not unique for collinear points:
    the rotation about the line is free)."""
    frames = np.stack([np.ones(len(gt)), np.arange(len(gt))], axis=1)
    fit, *_ = np.linalg.lstsq(frames, gt[:, :3, 3], rcond=None)
    err = np.linalg.norm(gt[:, :3, 3] - frames @ fit, axis=1)
    return dict(median=float(np.median(err)), rmse=float(np.sqrt(np.mean(err**2))))


def pose_rows(runs, evals, weak, external, gt_by_seq, snippets_by_seq=None) -> list[str]:
    """Each run and its initial networks, then for each test sequence the reference trajectories (the floors a
    pose network must beat: mean odometry, zero motion, constant forward motion, the straight line; and the
    weak poses, the ground truth itself); external files on the first. Snippet ATE over every window of the
    sequence, and over the cache's snippets with the count of windows the cache dropped."""
    snippets_by_seq = snippets_by_seq or {}
    lines = [
        "| trajectory | dataset | sequence | steps | device | snippet ATE (m), every 3-frame window | "
        "snippet ATE (m), the cache's snippets (windows dropped) | "
        "full: median (m) | full: RMSE (m) | snippet ATE (m), 5-frame windows | KITTI t_rel (%) / r_rel (deg/100 m) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def cell(sn):
        return f"{sn['mean']:.4f} ± {sn['std']:.4f}" if sn else "-"

    def row(name, seq, steps, device, every, kept, full, sn5=None, kitti=None):
        ds, s = seq.split("/")
        kt = f"{kitti['t_rel_percent']:.2f} / {kitti['r_rel_deg_per_100m']:.2f}" if kitti else "-"
        dropped = "-"
        if every and kept:
            dropped = str(every.get("dropped_by_cache", every["snippets"] - kept["snippets"]))
        kept_cell = f"{cell(kept)} ({dropped})" if kept else "-"
        lines.append(
            f"| {name} | {ds} | {s} | {steps} | {device} | {cell(every)} | {kept_cell} | "
            f"{full['median']:.3f} | {full['rmse']:.3f} | {cell(sn5)} | {kt} |"
        )

    def extra_protocols(gt, est):
        """The 5-frame windows and the KITTI devkit metric of a trajectory (None where too short)."""
        sn5 = evaluate_traj(gt, est, protocol="snippet5") if len(gt) >= 5 else None
        return sn5, kitti_metric(np.linalg.inv(est[0]) @ est, np.linalg.inv(gt[0]) @ gt)

    for r in runs:
        if not r["has_pose"]:
            continue
        for seq, e in evals[r["path"]].items():
            for which in ("trained", "untrained"):
                t = e.get(which, {})
                if "full_trajectory" not in t:
                    continue
                extra = (t.get("snippet_ate5"), t.get("kitti_odometry"))
                name, steps, device = (
                    (r["run"], r["steps"], r["device"]) if which == "trained" else (f"{r['run']} {INITIAL}", 0, "-")
                )
                row(
                    name,
                    seq,
                    steps,
                    device,
                    t.get("snippet_ate_all"),
                    t.get("snippet_ate"),
                    t["full_trajectory"],
                    *extra,
                )

    def reference(label, seq, est, device, full=None, kitti=True):
        gt = gt_by_seq.get(seq)
        if gt is None or len(est) != len(gt):
            return
        sn5, kt = extra_protocols(gt, est)
        row(
            label,
            seq,
            "-",
            device,
            evaluate_traj(gt, est, protocol="snippet3"),
            kept_windows_ate(gt, est, snippets_by_seq.get(seq)),
            full or evaluate_traj(gt, est, align="sim3", protocol="full"),
            sn5,
            kt if kitti else None,
        )

    for seq, gt in gt_by_seq.items():
        for label, path in weak:
            if seq_key(path) == seq:
                reference(label, seq, read_poses_file(path), "CPU (geometry)")
        reference("ground-truth poses", seq, gt, "-")
        reference(
            "mean odometry (every step the mean step vector, no rotation)",
            seq,
            mean_odometry(gt),
            "-",
            full=straight_line_full(gt),
        )
        reference("zero motion", seq, zero_motion(len(gt)), "-", full=zero_motion_full(gt), kitti=False)
        reference("straight line at constant speed", seq, straight_line(gt), "-", full=straight_line_full(gt))
        reference(
            "constant forward motion, no rotation",
            seq,
            constant_forward_motion(len(gt)),
            "-",
            full=straight_line_full(gt),
            kitti=False,
        )
    for label, path in external.items():
        reference(label, next(iter(gt_by_seq), None), read_poses_file(path), "-")
    return lines


# ablation column -> (heading, decimals, which side is better)
SUMMARY_COLS = {
    "abs_rel": ("Abs Rel", 3, "lower"),
    "a1": ("δ<1.25", 3, "higher"),
    "snippet_ate": ("snippet ATE (m)", 4, "lower"),
    "full_median": ("full: median (m)", 3, "lower"),
}
CLAIMS = [
    ("(a) the mask helps", "baseline_mask", "baseline_nomask", ("abs_rel", "snippet_ate")),
    ("(b) Pairwise-Matching beats the baseline", "pairwise_matching", "baseline_mask", ("abs_rel", "snippet_ate")),
    ("(c) Pairwise-Matching beats Prior-Weak-Pose", "pairwise_matching", "prior_weak_pose", ("abs_rel", "snippet_ate")),
    (
        "(c) Pairwise-Matching beats Direct-Weak-Pose (no pose network: depth only)",
        "pairwise_matching",
        "direct_weak_pose",
        ("abs_rel",),
    ),
]


def run_summary(ev: dict, which: str) -> dict:
    """A run's ablation numbers on the test sequences (None where not measured): Abs Rel and δ<1.25 at Table
    I's protocol (image-weighted), the snippet ATE over every window (``snippet_ate_of``; metres, window-weighted
    mean) and the full trajectory's median error (metres, mean over the sequences)."""
    depth = mean_depth(ev, which, TABLE1_KEY)
    poses = [e[which] for e in ev.values() if "full_trajectory" in e.get(which, {})]
    ates = [snippet_ate_of(p) for p in poses]
    snippets = sum(a["snippets"] for a in ates)
    return dict(
        abs_rel=None if depth is None else depth["abs_rel"],
        a1=None if depth is None else depth["a1"],
        snippet_ate=sum(a["mean"] * a["snippets"] for a in ates) / snippets if ates else None,
        full_median=float(np.mean([p["full_trajectory"]["median"] for p in poses])) if poses else None,
    )


def seed_stats(values) -> dict | None:
    """mean, std over seeds (ddof=1; None with one value) and n of the measured values; None if none is."""
    v = [x for x in values if x is not None]
    if not v:
        return None
    return dict(mean=float(np.mean(v)), std=float(np.std(v, ddof=1)) if len(v) > 1 else None, n=len(v))


def seed_groups(runs, evals, which="trained") -> dict:
    """(dataset, run name without ``@seed=N``) -> dict(runs, seeds, ``seed_stats`` of each summary column, and
    ``values``: each column's measured values, one per seed)."""
    members = {}
    for r in runs:
        members.setdefault((r["dataset"], r["group"]), []).append(r)
    out = {}
    for key, rs in members.items():
        per = [run_summary(evals[r["path"]], which) for r in rs]
        values = {c: [p[c] for p in per if p[c] is not None] for c in SUMMARY_COLS}
        out[key] = dict(
            runs=rs, seeds=[r["seed"] for r in rs], values=values, **{c: seed_stats(values[c]) for c in SUMMARY_COLS}
        )
    return out


def format_stat(s: dict | None, digits: int) -> str:
    if s is None:
        return "not measured"
    if s["std"] is None:
        return f"{s['mean']:.{digits}f} (n=1, no std)"
    return f"{s['mean']:.{digits}f} ± {s['std']:.{digits}f}"


def seed_tables(runs, evals) -> list[str]:
    """The grouped table (mean ± std over seeds, trained and initial networks, the constant depth) and the
    per-seed rows."""
    cols = " | ".join(name for name, _, _ in SUMMARY_COLS.values())
    lines = [f"| runs (seeds pooled) | dataset | n | seeds | {cols} |", "|" + "---|" * (4 + len(SUMMARY_COLS))]
    for which, suffix in (("trained", ""), ("untrained", f" {INITIAL}")):
        for (dataset, group), g in seed_groups(runs, evals, which).items():
            lines.append(
                f"| {group}{suffix} | {dataset} | {len(g['runs'])} | {', '.join(map(str, g['seeds']))} | "
                + " | ".join(format_stat(g[c], d) for c, (_, d, _) in SUMMARY_COLS.items())
                + " |"
            )
    for dataset, r in first_run_per_dataset(runs).items():
        m = mean_depth(evals[r["path"]], "trained", constant_key(TABLE1_KEY))
        if m is not None:
            cells = [f"{m[c]:.{d}f}" if c in m else "-" for c, (_, d, _) in SUMMARY_COLS.items()]
            lines.append(f"| {CONSTANT_DEPTH} | {dataset} | - | - | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Per seed:",
        "",
        f"| run | dataset | seed | steps | device | {cols} |",
        "|" + "---|" * (5 + len(SUMMARY_COLS)),
    ]
    for r in runs:
        s = run_summary(evals[r["path"]], "trained")
        cells = ["not measured" if s[c] is None else f"{s[c]:.{d}f}" for c, (_, d, _) in SUMMARY_COLS.items()]
        lines.append(
            f"| {r['run']} | {r['dataset']} | {r['seed']} | {r['steps']} | {r['device']} | " + " | ".join(cells) + " |"
        )
    return lines


def compare(better: dict | None, other: dict | None, metric: str) -> dict:
    """One claim on one metric: ``better``'s seeds against ``other``'s (``seed_groups`` entries). difference =
    mean(better) - mean(other), metric units, with its 95 % interval over seeds (Welch's) and the verdict:
    holds, does not hold or inconclusive (``seed_statistics.verdict``); not measured where a group lacks it."""
    a, b = (better or {}).get("values", {}).get(metric), (other or {}).get("values", {}).get(metric)
    if not a or not b:
        return dict(verdict="not measured", difference=None, interval=None, n=None)
    interval = welch_interval(a, b)
    return dict(
        verdict=verdict(interval, SUMMARY_COLS[metric][2] == "lower"),
        difference=float(np.mean(a) - np.mean(b)),
        interval=interval,
        n=(len(a), len(b)),
    )


def claim_verdict(rows) -> str:
    """A claim over its metrics: does not hold if it fails on one, holds if it holds on all, not measured if a
    metric is not, else inconclusive."""
    verdicts = [r["verdict"] for r in rows]
    if "does not hold" in verdicts:
        return "does not hold"
    if all(v == "holds" for v in verdicts):
        return "holds"
    return "not measured" if "not measured" in verdicts else "inconclusive"


def default_block() -> list:
    """One block whose variants are the runs of the variants' plain names (each variant at its own settings)."""
    return [dict(name="runs", groups={v: v for v in VARIANTS})]


def claims_section(runs, evals, blocks=None) -> list[str]:
    """The paper's claims checked on the seed groups of each dataset, per block (``blocks``: a list of dict(name,
    groups: variant -> run name without @seed=N; default: the plain variant names)); every word follows from
    the numbers."""
    groups = seed_groups(runs, evals)
    lines = [
        "Each claim compares the claimed-better variant with the other on the test sequences (Abs Rel at Table "
        "I's depth protocol, the snippet ATE over every window): difference = claimed-better minus other, in the "
        "metric's units, with its 95 % interval over seeds (Welch's t interval: the seeds of each variant are "
        "independent runs, unequal variances). Verdict: **holds** where the whole interval lies on the "
        "claimed-better side of zero, **does not hold** where it lies on the other side, **inconclusive** where "
        "it contains zero or a variant has a single seed.",
        "",
        "| block | claim | dataset | claimed better vs other | metric | difference | 95 % interval | n | verdict |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    summary = []
    for block in blocks or default_block():
        for dataset in dict.fromkeys(r["dataset"] for r in runs):
            for claim, better, other, metrics in CLAIMS:
                gb, go = block["groups"].get(better), block["groups"].get(other)
                rows = [compare(groups.get((dataset, gb)), groups.get((dataset, go)), m) for m in metrics]
                details = []
                for metric, c in zip(metrics, rows):
                    name, digits, _ = SUMMARY_COLS[metric]
                    head = f"| {block['name']} | {claim} | {dataset} | {gb} vs {go} | {name}"
                    if c["difference"] is None:
                        details.append(f"{name}: {c['verdict']}")
                        lines.append(f"{head} | - | - | - | {c['verdict']} |")
                        continue
                    diff, n = f"{c['difference']:+.{digits}f}", f"{c['n'][0]} vs {c['n'][1]}"
                    i = c["interval"]
                    ci = "no interval (one seed)" if i is None else f"[{i['low']:+.{digits}f}, {i['high']:+.{digits}f}]"
                    details.append(f"{name}: {c['verdict']}, {diff} {ci}")
                    lines.append(f"{head} | {diff} | {ci} | {n} | {c['verdict']} |")
                summary.append(
                    f"- {block['name']}, {claim} ({dataset}): **{claim_verdict(rows)}** ({'; '.join(details)})."
                )
    return lines + [""] + summary


def selection_section(choices) -> list[str]:
    """Each swept variant's trials on the validation sequences and the setting chosen (choose_setting's files)."""
    lines = [
        "Each variant's own weight was chosen on the validation sequences alone (seed 0), before any test "
        "sequence was scored; the test figures above are of the chosen settings.",
        "",
        "| variant | trial | validation sequences | metric | value | chosen |",
        "|---|---|---|---|---|---|",
    ]
    for c in choices:
        digits = SUMMARY_COLS[c["metric"]][1]
        for t in c["candidates"]:
            lines.append(
                f"| {c['variant']} | {t['run']} | {', '.join(t['sequences'])} | {c['metric_name']} | "
                f"{t['value']:.{digits}f} | {'**yes**' if t['run'] == c['chosen'] else ''} |"
            )
    return lines


def save_figure(fig, path: Path) -> str:
    """Write a matplotlib figure under a temporary name, rename it when complete, close it; returns the file name."""
    import matplotlib.pyplot as plt

    try:
        fig.tight_layout()
        with atomic_output(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=80)
    finally:
        plt.close(fig)
    return path.name


def placeholder_figure(path: Path, text: str) -> None:
    """A figure that says why there is nothing to draw (the workflow expects every figure file)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 1.5))
    ax.text(0.5, 0.5, text, ha="center", va="center", wrap=True)
    ax.axis("off")
    save_figure(fig, path)


def align_sim3(est, gt):
    from preprocess.geometry.trajectory import align

    return align(est, gt, "sim3")[0]


def trajectory_figure(runs, preds, weak, gt_by_seq, path: Path) -> str | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seqs = sorted(gt_by_seq)
    if not seqs:
        return None
    fig, axes = plt.subplots(1, len(seqs), figsize=(6 * len(seqs), 6), squeeze=False)
    for ax, seq in zip(axes[0], seqs):
        gt = gt_by_seq[seq]
        ax.plot(gt[:, 0, 3], gt[:, 2, 3], "k-", lw=2.5, label="ground truth")
        for r in runs:
            p = preds.get((r["path"], seq))
            if p is None or ("poses" not in p and "window_poses" not in p):
                continue
            poses, windows = (p["window_poses"], p["windows"]) if "window_poses" in p else (p["poses"], p["snippets"])
            traj = align_sim3(chain_snippets(poses, windows, len(gt)), gt)
            ax.plot(traj[:, 0, 3], traj[:, 2, 3], "-", lw=1.2, label=r["run"])
        for label, wpath in weak:
            if seq_key(wpath) == seq:
                w = align_sim3(read_poses_file(wpath), gt)
                ax.plot(w[:, 0, 3], w[:, 2, 3], "--", lw=1.2, label=label)
        ax.set_aspect("equal", "datalim")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("z (m)")
        ax.set_title(f"sequence {seq}, seen from above (Sim(3) aligned)")
        ax.legend(fontsize=8)
    return save_figure(fig, path)


def depth_figure(run, preds, caches, path: Path) -> str | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not caches:
        return None
    seq, cache = next(iter(caches.items()))
    p = preds.get((run["path"], seq))
    if p is None:
        return None
    with open_cache(cache, "train_cache") as f:
        n = len(f["images"])
        idx = np.linspace(0, n - 1, 3).astype(int)
        imgs = f["images"][list(idx)]
        gt = f["gt_depth"][list(idx)].astype(np.float32) if "gt_depth" in f else None
    cols = 3 if gt is not None else 2
    fig, axes = plt.subplots(3, cols, figsize=(5 * cols, 5), squeeze=False)
    for row, k in enumerate(idx):
        axes[row, 0].imshow(imgs[row].squeeze(), cmap="gray" if imgs.shape[-1] == 1 else None)
        axes[row, 1].imshow(1.0 / np.maximum(p["depth"][k].astype(np.float32), 1e-3), cmap="magma")
        if gt is not None:
            g = gt[row]
            axes[row, 2].imshow(np.where(g > 0, 1.0 / np.maximum(g, 1e-3), 0), cmap="magma")
        for ax in axes[row]:
            ax.axis("off")
    axes[0, 0].set_title(f"input ({seq})")
    axes[0, 1].set_title(f"predicted inverse depth ({run['run']})")
    if gt is not None:
        axes[0, 2].set_title("ground-truth inverse depth")
    return save_figure(fig, path)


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
