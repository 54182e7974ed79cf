"""Training options: one dataclass, every field with a help string; loadable from YAML and the command line.

The paper's hyperparameters are the defaults (Adam, lr 1e-4, betas 0.9 / 0.999, batch 4, 128 x 416, one scale,
snippet length 3, alpha 0.85, P_M 0.99, w_s 0.1, w_g 0.001, w_p 0.1, ResNet-50, 100 matches per pair).
The variant sets which geometric term is on (the rows of the paper's Table I).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from dataclasses import dataclass, field

import yaml

from preprocess.utils.errors import DataError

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
    photometric_augment: bool = opt(
        False,
        "photometric jitter alone (gain, contrast and colour, the same for every frame of a snippet); "
        "``augment`` turns it on together with the scale-crop and the flip",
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
    mount_augment_deg: float = opt(
        0.0,
        "turn the camera of the whole snippet (target and sources) by a random yaw and a random pitch, each "
        "uniform in +- this many degrees (images and matches by the homography K dR K^-1, every pose T -> D T "
        "D^-1, the bands without content masked): the direction of travel in the camera frame turns with it, so "
        "the pose network must read it from the images rather than learn it per scene; 0 = off (the paper)",
    )
    stride_augment: float = opt(
        0.0,
        "probability that a snippet's sources are taken two frames from the target instead of one (where the "
        "sequence has those frames; weak and ground-truth poses of the longer pairs; no matches, which are "
        "cached for adjacent frames only): the same scene at twice the speed, so a pose network trained on "
        "few sequences reads the step length from the images rather than learning it per scene; 0 = off "
        "(the paper)",
    )
    standstill_augment: float = opt(
        0.0,
        "probability that a snippet's sources are copies of its target: a car standing still (identity weak and "
        "ground-truth motions, the weak ones marked invalid, no matches) in any scene, where the cached "
        "snippets stand still rarely and in few scenes, so the pose network learns that unchanged images mean "
        "no motion rather than which scenes stand; 0 = off (the paper)",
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
    centre_disparity: float = opt(
        0.0,
        "with depth_normalization mean: pin each image's mean disparity logit at the logit of this sigmoid "
        "value, in (0, 1); the scale-free losses give the level no gradient, and left free it can drift to "
        "the sigmoid's bound, where the depth is flat and stops learning (0 = free, the original code's)",
    )
    init_weights: str = opt(
        "",
        "weights.pt of an earlier run to start the networks from (the same variant's networks, ResNet depth and "
        "snippet length; the optimizer starts fresh): fine-tuning a model trained elsewhere on a new drive's "
        "frames; '' = random initialisation (the paper)",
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
    w_step_ratio: float = opt(
        0.0,
        "inside the pose prior: the normalised difference of a snippet's two step lengths against the weak "
        "poses' (scale-free, so it gives the speed profile the unit directions leave out; snippets whose weak "
        "steps sum to 0.05 m or less are skipped); 0 = off (the paper)",
    )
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
    ema_decay: float = opt(
        0.0,
        "decay of an exponential moving average of the weights (d_t = min(ema_decay, (1 + t) / (10 + t)) at "
        "step t); weights.pt then holds the average and weights_raw.pt the last step's weights; 0 = off (the "
        "paper)",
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
    checkpoint_every: int = opt(
        500, "steps between checkpoints (weights, optimizer state and logs; batches follow from seed and step)"
    )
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
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.type in ("float", float) and not _is_finite_number(v):
                raise ValueError(f"{f.name} must be a finite number, got {v!r}")
            if "choices" in f.metadata and v not in f.metadata["choices"]:
                raise ValueError(f"{f.name} must be one of {f.metadata['choices']}, got {v!r}")
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {list(VARIANTS)}, got {self.variant!r}")
        if not 0 <= self.centre_disparity < 1:
            raise ValueError(f"centre_disparity must be 0 (off) or in (0, 1), got {self.centre_disparity}")
        if not 0 < self.mask_percentile <= 1:
            raise ValueError("mask_percentile must be in (0, 1]")
        if not 0 <= self.stride_augment <= 1:
            raise ValueError(f"stride_augment must be a probability in [0, 1], got {self.stride_augment}")
        if not 0 <= self.standstill_augment <= 1:
            raise ValueError(f"standstill_augment must be a probability in [0, 1], got {self.standstill_augment}")
        if not 0 <= self.ema_decay < 1:
            raise ValueError(f"ema_decay must be 0 (off) or in (0, 1), got {self.ema_decay}")
        if not 0 <= self.yaw_augment_deg < 45:
            raise ValueError(f"yaw_augment_deg must be in [0, 45) degrees, got {self.yaw_augment_deg}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _is_finite_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def finite_float(text: str) -> float:
    """argparse type: a finite number (NaN and infinities refused, the flag named by argparse)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return v


def positive_float(text: str) -> float:
    """argparse type: a finite number above 0."""
    v = finite_float(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be above 0, got {text!r}")
    return v


def non_negative_float(text: str) -> float:
    """argparse type: a finite number, 0 or above."""
    v = finite_float(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or above, got {text!r}")
    return v


def flag_bool(text: str) -> bool:
    """argparse type: true / false (also 1 / 0, yes / no, on / off)."""
    t = text.lower()
    if t in ("1", "true", "yes", "on"):
        return True
    if t in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"not true or false: {text!r}")


def config_value(path, key: str, value, ftype: str, choices=None):
    """``value`` of option ``key`` from the YAML file ``path``, checked against the option's type (``float``:
    a finite number; YAML 1.1 reads ``1e-4`` as a string, taken as the number) and ``choices``; a DataError
    naming the file and the key otherwise."""
    if choices is not None and value not in choices:
        raise DataError(path, f"{key}: {value!r} is not one of {choices}")
    if ftype == "float":
        if isinstance(value, str):
            try:
                value = float(value)
            except ValueError:
                raise DataError(path, f"{key}: {value!r} is not a number") from None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise DataError(path, f"{key}: {value!r} is not a number")
        if not math.isfinite(value):
            raise DataError(path, f"{key}: {value!r} is not a finite number")
        return float(value)
    if ftype == "int" and (isinstance(value, bool) or not isinstance(value, int)):
        raise DataError(path, f"{key}: {value!r} is not an integer")
    if ftype == "bool" and not isinstance(value, bool):
        raise DataError(path, f"{key}: {value!r} is not true or false")
    return value


def read_config(path) -> dict:
    """The options of one YAML setting file, each checked (``config_value``); unknown keys, invalid YAML or a
    file that is not a mapping: a DataError naming the file."""
    fields = {f.name: f for f in dataclasses.fields(Options)}
    with open(path) as fh:
        try:
            d = yaml.safe_load(fh)
        except (yaml.YAMLError, UnicodeDecodeError) as err:
            raise DataError(path, f"not valid YAML ({' '.join(str(err).split())})") from None
    if d is None:
        return {}
    if not isinstance(d, dict):
        raise DataError(path, f"not a mapping of training options (a {type(d).__name__})")
    unknown = sorted(str(k) for k in d if k not in fields)
    if unknown:
        raise DataError(path, f"unknown training options {unknown} (see train/options.py)")
    return {k: config_value(path, k, v, str(fields[k].type), fields[k].metadata.get("choices")) for k, v in d.items()}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description="Train the depth and pose networks (DeepMatchVO variants).")
    p.add_argument("--config", action="append", default=[], help="YAML file(s) of options, applied in order")
    for f in dataclasses.fields(Options):
        kw = dict(help=f.metadata["help"].replace("%", "%%"), default=None)  # argparse formats help with %
        if f.type in ("bool", bool):
            kw["type"] = flag_bool
        elif f.type in ("list", list):
            kw["nargs"] = "+"
        else:
            kw["type"] = {"int": int, "float": finite_float, "str": str}.get(str(f.type), str)
        if "choices" in f.metadata:
            kw["choices"] = f.metadata["choices"]
        p.add_argument("--" + f.name.replace("_", "-"), dest=f.name, **kw)
    return p


def parse_options(argv=None) -> Options:
    """Defaults < the variant's settings < YAML configs (in order) < command-line flags. A bad setting file or
    value is a DataError (the file and key named)."""
    a = build_parser().parse_args(argv)
    merged: dict = {}
    for path in a.config:
        merged.update(read_config(path))
    merged.update({k: v for k, v in vars(a).items() if k != "config" and v is not None})
    variant = merged.get("variant", Options.variant)
    if variant not in VARIANTS:
        raise DataError("training options", f"variant must be one of {list(VARIANTS)}, got {variant!r}")
    base = Options(variant=variant).apply_variant().to_dict()
    try:
        return Options.from_dict({**base, **merged})
    except ValueError as err:
        raise DataError("training options", str(err)) from None


def dump(opts: Options) -> str:
    return yaml.safe_dump(json.loads(json.dumps(opts.to_dict())), sort_keys=False)
