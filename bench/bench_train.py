"""Benchmark: one training step (forward, backward, Adam) per variant, encoder and image size, the trainer's
step against a baseline in the same run, and the data loader.

Baseline: fp32 networks and the per-parameter (for-loop) Adam with the gradients masked one parameter at a time,
the trainer's step before bfloat16 and fused Adam. Trainer: ``Trainer.train_step`` itself, the networks under
the precision ``auto`` resolves to (bfloat16 on a CPU with AMX / AVX-512 BF16 or on a CUDA GPU), fused Adam whose
``found_inf`` skips a non-finite step. Batch 4 from caches of the embedded dataset at each ``--sizes`` (rendered
here unless --cache is given, which fixes the size to the cache's), on this CPU and on a GPU when one is present.
Prints seconds per step, the speedup, and the data loader's margin.

    python bench/bench_train.py [--steps 5] [--layers 18 50] [--sizes 128x416 64x208] [--variants pairwise_matching]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parent.parent

from train import distributed  # noqa: E402
from train.data import SnippetDataset  # noqa: E402
from train.model import DepthPoseModel, batch_losses  # noqa: E402
from train.options import VARIANTS, Options  # noqa: E402
from train.trainer import Trainer, collate  # noqa: E402


def make_cache(tmp: Path, sizes: list[tuple[int, int]]) -> list[Path]:
    from preprocess.data import synthetic
    from preprocess.stages import build_cache, features, match_pairs, weak_poses

    synthetic.generate_sequence(tmp / "data", "00", dict(seed=0, width=832, height=256, num_frames=16))
    man = synthetic.write_manifest(tmp / "m.yaml", tmp / "data")
    features.main({}, man, "s", "00", tmp / "f.h5")
    features.main({}, man, "s", "00", tmp / "fs.h5", stereo=True)
    match_pairs.main({}, tmp / "f.h5", tmp / "m.h5", threads=2)
    weak_poses.main(
        {}, man, "s", "00", tmp / "f.h5", tmp / "m.h5", tmp / "w.h5", tmp / "w.txt", stereo_h5=tmp / "fs.h5"
    )
    caches = [tmp / f"cache_{h}x{w}.h5" for h, w in sizes]
    for (h, w), out in zip(sizes, caches):
        build_cache.main(dict(height=h, width=w), man, "s", "00", tmp / "f.h5", tmp / "m.h5", tmp / "w.h5", out)
    return caches


def time_steps(opts, batch, device, steps, recipe: str, cache: Path, tmp: Path) -> float:
    """Median seconds of a step after two warm-ups; ``recipe`` is ``baseline`` or ``trainer`` (module docstring)."""
    torch.manual_seed(0)
    if recipe == "trainer":  # the trainer's own step, on a Trainer built for this cache
        opts = dataclasses.replace(opts, train_caches=[str(cache)], precision="auto", out_dir=str(tmp / "run"))
        trainer = Trainer(opts, tmp / "run", device, distributed.Context(), log=lambda m: None)

        def step():
            trainer.train_step(trainer.model, batch)

    else:  # the trainer's step before bfloat16 and fused Adam
        model = DepthPoseModel(opts).to(device)
        optim = torch.optim.Adam(model.parameters(), lr=1e-4, foreach=False)
        on_device = {k: v.to(device) for k, v in batch.items()}

        def step():
            loss, _ = batch_losses(model, on_device, opts)
            optim.zero_grad(set_to_none=True)
            loss.backward()
            finite = torch.isfinite(loss.detach()).float()
            for p in model.parameters():
                if p.grad is not None:
                    p.grad.mul_(finite).nan_to_num_(0.0)
            optim.step()

    times = []
    for k in range(steps + 2):
        if device.type == "cuda":
            torch.cuda.synchronize()
        t = time.perf_counter()
        step()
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
    p.add_argument("--sizes", nargs="+", default=["128x416", "64x208"], help="cache sizes HxW to render and time")
    p.add_argument("--cache", type=Path, help="a train_cache.h5 (default: render a small one)")
    p.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    sizes = [tuple(int(v) for v in x.split("x")) for x in a.sizes]
    with tempfile.TemporaryDirectory() as tmpd:
        caches = [a.cache] if a.cache else make_cache(Path(tmpd), sizes)
        devices = [torch.device("cpu")] + ([torch.device("cuda")] if torch.cuda.is_available() else [])
        print(
            "\n| device | encoder | size | variant | baseline s/step (fp32, loop Adam) | trainer s/step | speedup "
            "| trainer images/s | loader margin |"
        )
        print("|---|---|---|---|---|---|---|---|---|")
        for cache in caches:
            ds = SnippetDataset([cache])
            n = min(len(ds), 32)
            t = time.perf_counter()
            items = [ds[k % len(ds)] for k in range(n)]
            load = (time.perf_counter() - t) / n
            batch = collate(items[:4])
            size = "x".join(str(v) for v in batch["target"].shape[-2:])
            for dev in devices:
                for layers in a.layers:
                    for v in a.variants:
                        opts = Options(variant=v).apply_variant()
                        opts.num_layers = layers
                        base = time_steps(opts, batch, dev, a.steps, "baseline", cache, Path(tmpd))
                        new = time_steps(opts, batch, dev, a.steps, "trainer", cache, Path(tmpd))
                        # one step consumes 4 snippets; the loader's time for them relative to the step
                        margin = new / (4 * load)
                        print(
                            f"| {dev.type} | ResNet-{layers} | {size} | {v} | {base:.3f} | {new:.3f} | "
                            f"{base / new:.2f}x | {4 / new:.1f} | {margin:.0f}x |"
                        )
    print(
        "\nloader margin = training-step time / time to load its 4 snippets in one process (>= 10x: loading "
        "does not limit training even without worker processes)."
    )


if __name__ == "__main__":
    main()
