"""The command line the pose diagnostics share (bench/photometric_at_truth.py, bench/prior_balance.py): a trained
run's folder, the caches to score it on and torch's CPU threads; the run's networks, which must have a pose network."""

from __future__ import annotations

import argparse

import torch

from train.trainer import load_model


def parse_pose_run(description: str, caches_help: str):
    """(arguments, the run's model in eval mode) from the command line; exits naming the run if its variant has
    no pose network (Direct-Weak-Pose)."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--run", required=True, help="run folder with weights.pt (a variant with a pose network)")
    p.add_argument("--caches", nargs="+", required=True, help=caches_help)
    p.add_argument("--threads", type=int, default=1, help="CPU threads for torch")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    model = load_model(f"{a.run}/weights.pt")
    if model.pose is None:
        raise SystemExit(f"{a.run}: variant {model.opts.variant} has no pose network")
    return a, model
