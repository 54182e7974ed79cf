"""The report's figures: the test trajectories (Sim(3)-aligned) and the depth maps, or a placeholder that says why
there is none."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from preprocess.data.kitti import read_poses_file
from preprocess.utils.h5io import open_cache
from preprocess.utils.outputs import atomic_output

from .evaluate import chain_snippets
from .report_tables import seq_key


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
