"""The report's tables: depth (Table I, II, the border / interior split, the Eigen split) and pose (Table III)
with their reference rows; each number read from the evaluation JSON files."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from preprocess.data.kitti import read_poses_file
from preprocess.utils.errors import DataError

from ..weights_io import load_weights_file
from .evaluate import (
    constant_forward_motion,
    kept_windows_ate,
    kitti_metric,
    mean_odometry,
    straight_line,
    straight_line_full,
    zero_motion,
    zero_motion_full,
)
from .evaluate_trajectory import evaluate as evaluate_traj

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


def full_sources_table(runs, evals, gt_by_seq) -> list[str]:
    """Where each trained run's full-trajectory error comes from on each test sequence
    (``evaluate.full_error_sources``), beside the straight line's median; no lines where no evaluation has it."""
    lines = []
    for r in runs:
        for seq, e in evals[r["path"]].items():
            src = e.get("trained", {}).get("full_trajectory_sources")
            if not src:
                continue
            ds, s = seq.split("/")
            gt = gt_by_seq.get(seq)
            line = f"{straight_line_full(gt)['median']:.3f}" if gt is not None else "-"
            cells = [f"{src[k]:.3f}" if src.get(k) is not None else "-" for k in ("rotation", "direction", "length")]
            corr = src.get("length_correlation")
            cells.append(f"{corr:.2f}" if corr is not None else "-")
            full = e["trained"]["full_trajectory"]["median"]
            lines.append(f"| {r['run']} | {ds} | {s} | {full:.3f} | " + " | ".join(cells) + f" | {line} |")
    if not lines:
        return []
    return [
        "| run | dataset | sequence | full: median (m) | with only its rotations | with only its translation "
        "directions | with only its step lengths | step lengths' correlation with the truth | straight line (m) |",
        "|---|---|---|---|---|---|---|---|---|",
        *lines,
    ]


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


def snippet_ate_of(ev: dict) -> dict:
    """The snippet ATE of one evaluation over every window of the sequence (``snippet_ate_all``), or over the
    cache's snippets where the predictions are of code that scored only those."""
    return ev.get("snippet_ate_all") or ev["snippet_ate"]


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
