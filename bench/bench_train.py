"""Benchmark: one training step (forward, backward, Adam) per variant and encoder, and the data loader.

Batch 4 at 128 x 416 from a cache of the embedded dataset (rendered here unless --cache is given), on this
CPU and on a GPU when one is present. Prints images per second, and the data loader's snippets per second
measured in the same run, so the ratio says whether loading could limit training.

    python bench/bench_train.py [--steps 5] [--layers 18 50] [--cache results/synthetic/00/train_cache.h5]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
import yaml

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from train.data import SnippetDataset  # noqa: E402
from train.model import DepthPoseModel, batch_losses  # noqa: E402
from train.options import VARIANTS, Options  # noqa: E402
from train.trainer import collate  # noqa: E402


def make_cache(tmp: Path) -> Path:
    from preprocess.data import synthetic
    from preprocess.stages import build_cache, features, match_pairs, weak_poses

    synthetic.generate_sequence(tmp / "data", "00", dict(seed=0, width=832, height=256, num_frames=16))
    man = tmp / "m.yaml"
    man.write_text(
        yaml.safe_dump(
            {
                "datasets": {
                    "s": {
                        "format": "synthetic",
                        "root": str(tmp / "data"),
                        "sequences": ["00"],
                        "camera": "image_2",
                        "stereo_camera": "image_3",
                        "splits": {"train": ["00"]},
                    }
                }
            }
        )
    )
    features.main({}, man, "s", "00", tmp / "f.h5")
    features.main({}, man, "s", "00", tmp / "fs.h5", stereo=True)
    match_pairs.main({}, tmp / "f.h5", tmp / "m.h5", threads=2)
    weak_poses.main(
        {}, man, "s", "00", tmp / "f.h5", tmp / "m.h5", tmp / "w.h5", tmp / "w.txt", stereo_h5=tmp / "fs.h5"
    )
    build_cache.main({}, man, "s", "00", tmp / "f.h5", tmp / "m.h5", tmp / "w.h5", tmp / "cache.h5")
    return tmp / "cache.h5"


def time_steps(opts, batch, device, steps):
    torch.manual_seed(0)
    model = DepthPoseModel(opts).to(device)
    optim = torch.optim.Adam(model.parameters(), lr=1e-4)
    batch = {k: v.to(device) for k, v in batch.items()}
    times = []
    for k in range(steps + 2):
        if device.type == "cuda":
            torch.cuda.synchronize()
        t = time.perf_counter()
        loss, _ = batch_losses(model, batch, opts)
        optim.zero_grad()
        loss.backward()
        optim.step()
        if device.type == "cuda":
            torch.cuda.synchronize()
        if k >= 2:  # two warm-up steps
            times.append(time.perf_counter() - t)
    return float(np.median(times))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=5, help="timed steps per configuration (after 2 warm-ups)")
    p.add_argument("--layers", type=int, nargs="+", default=[18, 50], help="ResNet depths")
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), help="variants to time")
    p.add_argument("--cache", type=Path, help="a train_cache.h5 (default: render a small one)")
    p.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    with tempfile.TemporaryDirectory() as tmpd:
        cache = a.cache or make_cache(Path(tmpd))
        ds = SnippetDataset([cache])
        n = min(len(ds), 32)
        t = time.perf_counter()
        items = [ds[k % len(ds)] for k in range(n)]
        load = (time.perf_counter() - t) / n
        batch = collate(items[:4])
        devices = [torch.device("cpu")] + ([torch.device("cuda")] if torch.cuda.is_available() else [])
        print(f"\ndata loader: {1 / load:.1f} snippets/s in one process ({1e3 * load:.1f} ms per snippet of 3 frames)")
        print("\n| device | encoder | variant | s/step | images/s | loader margin |")
        print("|---|---|---|---|---|---|")
        for dev in devices:
            for layers in a.layers:
                for v in a.variants:
                    opts = Options(variant=v).apply_variant()
                    opts.num_layers = layers
                    s = time_steps(opts, batch, dev, a.steps)
                    # one step consumes 4 snippets; the loader's time for them relative to the step
                    margin = s / (4 * load)
                    print(f"| {dev.type} | ResNet-{layers} | {v} | {s:.3f} | {4 / s:.1f} | {margin:.0f}x |")
    print(
        "\nloader margin = training-step time / time to load its 4 snippets in one process (>= 10x: loading "
        "does not limit training even without worker processes)."
    )


if __name__ == "__main__":
    main()
