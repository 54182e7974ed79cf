"""The report: the paper's Tables I-III regenerated from the metrics files, with the trajectory and depth figures.

Every number is read from the evaluation JSON files (``results/train/{dataset}/{run}/eval/{sequence}.json``),
the weak-pose trajectories and the training runs' saved options; nothing is typed by hand. Each row says the
dataset, the split and sequences, the protocol, the steps trained and the device.

    python -m train.report --out results/report.md --runs RUN_DIR [RUN_DIR ...] --caches CACHE [...] \
        --weak WEAK_TXT [...] [--external NAME=KITTI_FILE ...]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

import numpy as np
import torch

from preprocess.h5io import open_cache
from preprocess.kitti import read_poses_file

from .evaluate import chain_snippets
from .evaluate_trajectory import evaluate as evaluate_traj

DEPTH_COLS = [("abs_rel", "Abs Rel"), ("sq_rel", "Sq Rel"), ("rmse", "RMSE"), ("rmse_log", "RMSE log"),
              ("a1", "δ<1.25"), ("a2", "δ<1.25²"), ("a3", "δ<1.25³")]


def run_info(run_dir: Path) -> dict:
    w = torch.load(run_dir / "weights.pt", map_location="cpu", weights_only=False)
    o = w["options"]
    return dict(run=run_dir.name, dataset=run_dir.parent.name, steps=w.get("steps", o["max_steps"]),
                device=w.get("device_name", w.get("device", "?")), encoder=f"ResNet-{o['num_layers']}",
                variant=o["variant"], has_pose=w["pose"] is not None)


def seq_key(path) -> str:
    """``dataset/sequence`` of a file under results/{dataset}/{sequence}/."""
    p = Path(path)
    return f"{p.parent.parent.name}/{p.parent.name}"


def _lookup(d: dict, key):
    for k in (key if isinstance(key, tuple) else (key,)):
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def depth_table(runs, evals, key="depth") -> list[str]:
    """One row per run: image-weighted means over the test sequences of the metrics at ``key`` (a name or a
    path of names in the evaluation JSON)."""
    head = "| run | dataset | split (sequences) | protocol | steps | device | " + " | ".join(c for _, c in DEPTH_COLS) + " |"
    lines = [head, "|" + "---|" * (6 + len(DEPTH_COLS))]
    for r in runs:
        ev = evals[r["path"]]
        ms = [m for m in (_lookup(e["trained"], key) for e in ev.values()) if m and m.get("images")]
        if not ms:
            continue
        n = sum(m["images"] for m in ms)
        vals = {c: sum(m[c] * m["images"] for m in ms) / n for c, _ in DEPTH_COLS}
        cap = ms[0]["cap_m"]
        where = (f"full resolution {ms[0]['resolution']}, {ms[0]['resize']} resized" if "resize" in ms[0]
                 else "training resolution")
        crop = ", Garg crop" if ms[0].get("garg_crop") else ""
        proto = f"median scaling, cap {cap:.0f} m{crop}, {where}, {n} images"
        lines.append(f"| {r['run']} | {r['dataset']} | test ({', '.join(k.split('/')[1] for k in ev)}) | {proto} | {r['steps']} | {r['device']} | "
                     + " | ".join(f"{vals[c]:.3f}" for c, _ in DEPTH_COLS) + " |")
    return lines


def pose_rows(runs, evals, weak, external, gt_by_seq) -> list[str]:
    lines = ["| trajectory | dataset | sequence | steps | device | snippet ATE (m), protocol snippet3 | "
             "full: median (m) | full: RMSE (m) |", "|---|---|---|---|---|---|---|---|"]
    for r in runs:
        if not r["has_pose"]:
            continue
        for seq, e in evals[r["path"]].items():
            for which in ("trained", "untrained"):
                t = e.get(which, {})
                if "snippet_ate" not in t:
                    continue
                name = r["run"] if which == "trained" else f"{r['run']} (untrained networks)"
                lines.append(f"| {name} | {r['dataset']} | {seq.split('/')[1]} | {r['steps'] if which == 'trained' else 0} | "
                             f"{r['device']} | {t['snippet_ate']['mean']:.4f} ± {t['snippet_ate']['std']:.4f} | "
                             f"{t['full_trajectory']['median']:.3f} | {t['full_trajectory']['rmse']:.3f} |")
    for label, path in list(weak.items()) + list(external.items()):
        key = seq_key(path) if label.startswith("weak") else next(iter(gt_by_seq), None)
        if key not in gt_by_seq:
            continue
        gt = gt_by_seq[key]
        est = read_poses_file(path)
        if len(est) != len(gt):
            continue
        sn = evaluate_traj(gt, est, protocol="snippet3")
        full = evaluate_traj(gt, est, align="sim3", protocol="full")
        ds, seq = key.split("/")
        lines.append(f"| {label} | {ds} | {seq} | - | CPU (geometry) | {sn['mean']:.4f} ± {sn['std']:.4f} | "
                     f"{full['median']:.3f} | {full['rmse']:.3f} |")
    return lines


def save_figure(fig, path: Path) -> str:
    """Write a matplotlib figure under a temporary name, rename it when complete, close it; returns the file name."""
    import matplotlib.pyplot as plt

    tmp = path.with_name(path.name + ".tmp.png")
    fig.tight_layout()
    fig.savefig(tmp, dpi=80)
    plt.close(fig)
    os.replace(tmp, path)
    return path.name


def align_sim3(est, gt):
    from preprocess.trajectory import align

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
            if p is None or "poses" not in p:
                continue
            traj = align_sim3(chain_snippets(p["poses"], p["snippets"], len(gt)), gt)
            ax.plot(traj[:, 0, 3], traj[:, 2, 3], "-", lw=1.2, label=r["run"])
        for label, wpath in weak.items():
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


def build(out: Path, run_dirs, caches, weak_files, external, title="Report", default_run=None) -> str:
    runs = []
    evals, preds = {}, {}
    for d in map(Path, run_dirs):
        info = run_info(d)
        info["path"] = str(d)
        runs.append(info)
        ds = info["dataset"]
        evals[str(d)] = {f"{ds}/{p.stem}": json.loads(p.read_text()) for p in sorted((d / "eval").glob("*.json"))}
        for p in sorted((d / "predictions").glob("*.npz")):
            preds[(str(d), f"{ds}/{p.stem}")] = dict(np.load(p))
    cache_by_seq = {seq_key(c): Path(c) for c in caches}
    gt_by_seq = {}
    for seq, c in cache_by_seq.items():
        with open_cache(c, "train_cache") as f:
            if "gt_poses" in f:
                gt_by_seq[seq] = f["gt_poses"][()]
    weak = {f"weak poses ({seq_key(w)})": Path(w) for w in weak_files}
    ext = {k: Path(v) for k, v in external.items()}
    out.parent.mkdir(parents=True, exist_ok=True)
    traj_png = trajectory_figure(runs, preds, weak, gt_by_seq, out.with_name(out.stem + "_trajectories.png"))
    main_run = next((r for r in runs if r["run"] == default_run), runs[0] if runs else None)
    depth_png = depth_figure(main_run, preds, cache_by_seq, out.with_name(out.stem + "_depth.png")) if runs else None
    machine = f"{platform.machine()}, {os.cpu_count()} CPU cores, torch {torch.__version__}"
    lines = [f"# {title}", "", f"Generated from the metrics files by `train/report.py` on {machine}. Training "
             "device per row. The embedded dataset is synthetic and the runs are short CPU runs: these numbers are "
             "not comparable with the paper's KITTI figures (see README).", ""]
    lines += ["## Table I: ablation (depth, test split)", "", "Depth at the ground truth's full resolution, the "
              "prediction's disparity resized to it (monodepth2's protocol); Table II adds the other protocols.", ""]
    lines += depth_table(runs, evals, ("depth_full_resolution", "disparity_resized_cap80")) + [""]
    default = [r for r in runs if r["run"] == (default_run or runs[0]["run"])]
    table2 = depth_table(default, evals)
    for key in ("depth_cap50", ("depth_full_resolution", "disparity_resized_cap80"),
                ("depth_full_resolution", "disparity_resized_cap50"), ("depth_full_resolution", "depth_resized_cap80")):
        table2 += depth_table(default, evals, key)[2:]
    lines += ["## Table II: depth", ""] + table2 + [""]
    lines += ["## Table III: pose", "", "Snippet ATE: the field's protocol (3-frame windows, positions relative to the "
              "first frame, one least-squares scale per window; mean ± std). Full: snippet motions averaged and "
              "chained, Sim(3)-aligned to ground truth, translation error.", ""]
    lines += pose_rows(runs, evals, weak, ext, gt_by_seq) + [""]
    if traj_png:
        lines += [f"![trajectories]({traj_png})", ""]
    if depth_png:
        lines += [f"![depth]({depth_png})", ""]
    text = "\n".join(lines) + "\n"
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, out)
    return text


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True, help="report .md to write (figures beside it)")
    p.add_argument("--runs", nargs="+", required=True, help="training run folders (results/train/DATASET/RUN)")
    p.add_argument("--caches", nargs="+", required=True, help="train_cache.h5 of the test sequences")
    p.add_argument("--weak", nargs="*", default=[], help="weak_poses.txt of the test sequences")
    p.add_argument("--external", nargs="*", default=[], help="NAME=KITTI_FILE extra trajectories (e.g. ORB-SLAM2)")
    p.add_argument("--title", default="Report", help="report title")
    p.add_argument("--default-run", help="run of Table II and the depth figure (default: the first of --runs)")
    a = p.parse_args(argv)
    ext = dict(e.split("=", 1) for e in a.external)
    build(a.out, a.runs, a.caches, a.weak, ext, a.title, a.default_run)


if __name__ == "__main__":
    main()
