"""Training options: one dataclass, every field with a help string; loadable from YAML and the command line.

The paper's hyperparameters are the defaults (Adam, lr 1e-4, betas 0.9 / 0.999, batch 4, 128 x 416, one scale,
snippet length 3, alpha 0.85, P_M 0.99, w_s 0.1, w_g 0.001, w_p 0.1, ResNet-50, 100 matches per pair).
The variant sets which geometric term is on (the rows of the paper's Table I).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from dataclasses import dataclass, field

import yaml

VARIANTS = {
    # name: (percentile mask, w_g, w_p, pose network)
    "baseline_nomask": dict(use_mask=False, w_geo=0.0, w_pose=0.0, pose_source="network"),
    "baseline_mask": dict(use_mask=True, w_geo=0.0, w_pose=0.0, pose_source="network"),
    "pairwise_matching": dict(use_mask=True, w_geo=0.001, w_pose=0.0, pose_source="network"),
    "prior_weak_pose": dict(use_mask=True, w_geo=0.0, w_pose=0.1, pose_source="network"),
    "direct_weak_pose": dict(
        use_mask=True, w_geo=0.0, w_pose=0.0, pose_source="weak", depth_normalization="none", init_depth=10.0
    ),
}


def opt(default, help, **kw):
    return field(default=default, metadata=dict(help=help, **kw))


@dataclass
class Options:
    # data
    train_caches: list = opt(None, "train_cache.h5 files of the train split")
    val_caches: list = opt(None, "train_cache.h5 files of the val split (validation loss and pose error)")
    num_matches: int = opt(100, "matches sampled per (target, source) pair, fresh each epoch")
    num_workers: int = opt(0, "DataLoader worker processes (each opens the caches read-only, lazily)")
    augment: bool = opt(
        False,
        "photometric jitter, scale-crop and flip (K, matches and poses transformed with "
        "the images, so every variant may use it)",
    )
    flip: bool = opt(
        False,
        "horizontal flip of the whole snippet with probability 0.5 (K, matches, weak and "
        "ground-truth poses mirrored): a sequence's left turns become right turns",
    )
    yaw_augment_deg: float = opt(
        0.0,
        "turn each source by a further random yaw, uniform in +- this many degrees (the image "
        "re-rendered by the homography K dR K^-1, its matches and poses moved with it, the band "
        "without content masked): decouples the rotation from the scene, so a pose network "
        "trained on few sequences learns to read turns from the images; 0 = off (the paper)",
    )
    # model
    variant: str = opt("pairwise_matching", "one of " + ", ".join(VARIANTS), choices=list(VARIANTS))
    num_layers: int = opt(50, "ResNet depth of the depth encoder: 18 or 50 (paper: 50)", choices=[18, 34, 50])
    min_depth: float = opt(0.1, "lower bound of the predicted depth (sigmoid range), metres")
    max_depth: float = opt(100.0, "upper bound of the predicted depth, metres")
    depth_normalization: str = opt(
        "mean",
        "depth the warp uses: mean = 1 / (disp / mean(disp)) per image (the "
        "original code's, scale-free); none = the network's depth (Direct-Weak-Pose, "
        "metric weak poses)",
        choices=["mean", "none"],
    )
    init_depth: float = opt(
        0.0,
        "initial depth of the decoder everywhere, metres (0 = default initialisation; "
        "Direct-Weak-Pose: 10 m, the metric range of a driving scene)",
    )
    pose_rotation_scale: float = opt(0.01, "factor on the pose network's Euler angles (radians; SfMLearner: 0.01)")
    pose_translation_scale: float = opt(
        0.1,
        "factor on the pose network's translation, in the units of the "
        "mean-normalised warp depth (one frame of driving is about 0.1 of them: "
        "1 m over a mean inverse depth of 0.1 / m; SfMLearner's 0.01 stalls)",
    )
    # loss
    alpha: float = opt(0.85, "SSIM weight in the image loss")
    use_mask: bool = opt(True, "percentile mask on the image loss (set by the variant)")
    mask_percentile: float = opt(0.99, "P_M: pixels above this quantile of the image loss are dropped")
    w_smooth: float = opt(0.1, "w_s, edge-aware smoothness of the mean-normalised disparity")
    w_geo: float = opt(0.001, "w_g, epipolar distance of the matches (set by the variant)")
    w_pose: float = opt(0.0, "w_p, weak-pose prior (set by the variant)")
    w_rot: float = opt(1.0, "w_r inside the pose prior (Euler angles, radians)")
    w_trans: float = opt(1.0, "w_t inside the pose prior (unit translations)")
    pose_source: str = opt(
        "network", "network: the pose net; weak: the cached weak poses (Direct-Weak-Pose)", choices=["network", "weak"]
    )
    # optimisation
    batch_size: int = opt(4, "snippets per step")
    learning_rate: float = opt(1e-4, "Adam learning rate")
    pose_learning_rate: float = opt(0.0, "Adam learning rate of the pose network (0 = learning_rate)")
    lr_schedule: str = opt(
        "constant",
        "constant (the paper), or step: the learning rate x 0.1 for the last 20 % of max_steps",
        choices=["constant", "step"],
    )
    beta1: float = opt(0.9, "Adam beta1")
    beta2: float = opt(0.999, "Adam beta2")
    max_steps: int = opt(200000, "optimizer steps to train")
    seed: int = opt(0, "seed of weights, sampling order and match sampling")
    precision: str = opt(
        "fp32",
        "networks' forward passes: fp32, bf16 (autocast; warp, mask and losses stay "
        "float32) or auto (bf16 where the device has bfloat16 units: a CUDA GPU or a CPU with "
        "AMX / AVX-512 BF16)",
        choices=["auto", "fp32", "bf16"],
    )
    device: str = opt("auto", "auto (CUDA if present, else CPU), cpu or cuda")
    threads: int = opt(0, "CPU threads for torch (0 = torch's default)")
    # logging and checkpoints
    log_every: int = opt(10, "steps between CSV rows (every loss term)")
    val_every: int = opt(500, "steps between validations (0 = only at the end)")
    checkpoint_every: int = opt(500, "steps between checkpoints (weights + optimizer + RNG states)")
    out_dir: str = opt("results/train/run", "folder for weights, options.yaml, log.csv")

    @classmethod
    def from_dict(cls, d: dict) -> "Options":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown training options: {sorted(unknown)}")
        o = cls(**d)
        o.validate()
        return o

    def apply_variant(self) -> "Options":
        for k, v in VARIANTS[self.variant].items():
            setattr(self, k, v)
        return self

    def validate(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {list(VARIANTS)}, got {self.variant!r}")
        if not 0 < self.mask_percentile <= 1:
            raise ValueError("mask_percentile must be in (0, 1]")
        if not 0 <= self.yaw_augment_deg < 45:
            raise ValueError(f"yaw_augment_deg must be in [0, 45) degrees, got {self.yaw_augment_deg}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description="Train the depth and pose networks (DeepMatchVO variants).")
    p.add_argument("--config", action="append", default=[], help="YAML file(s) of options, applied in order")
    for f in dataclasses.fields(Options):
        kw = dict(help=f.metadata["help"], default=None)
        if f.type in ("bool", bool):
            kw["type"] = lambda s: s.lower() in ("1", "true", "yes", "on")
        elif f.type in ("list", list):
            kw["nargs"] = "+"
        else:
            kw["type"] = {"int": int, "float": float, "str": str}.get(str(f.type), str)
        if "choices" in f.metadata:
            kw["choices"] = f.metadata["choices"]
        p.add_argument("--" + f.name.replace("_", "-"), dest=f.name, **kw)
    return p


def parse_options(argv=None) -> Options:
    """Defaults < the variant's settings < YAML configs (in order) < command-line flags."""
    a = build_parser().parse_args(argv)
    merged: dict = {}
    for path in a.config:
        with open(path) as fh:
            merged.update(yaml.safe_load(fh) or {})
    merged.update({k: v for k, v in vars(a).items() if k != "config" and v is not None})
    variant = merged.get("variant", Options.variant)
    base = Options(variant=variant).apply_variant().to_dict()
    explicit = {k: v for k, v in merged.items() if k in base}
    unknown = set(merged) - set(base)
    if unknown:
        raise SystemExit(f"error: unknown training options {sorted(unknown)} in {a.config}")
    opts = Options.from_dict({**base, **explicit})
    return opts


def dump(opts: Options) -> str:
    return yaml.safe_dump(json.loads(json.dumps(opts.to_dict())), sort_keys=False)
