"""Training loop: deterministic batches, CSV logging, validation, atomic checkpoints, exact resume.

Batch order: epoch e uses a permutation of the snippets drawn from (seed, e); step s is batch s mod
(snippets // batch) of epoch s // (snippets // batch). Match sampling depends on (seed, epoch, index) only.
So a run resumed from a checkpoint at step s sees exactly the batches an uninterrupted run sees, and CPU
training continues to the same weights.

    python -m train.trainer --config train/configs/cpu_small.yaml --variant pairwise_matching \
        --train-caches results/synthetic/00/train_cache.h5 --out-dir results/train/x
"""

from __future__ import annotations

import csv
import hashlib
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

from preprocess.utils.code_version import code_version
from preprocess.utils.errors import DataError, cli_entry
from preprocess.utils.hardware import cpu_has_bf16
from preprocess.utils.outputs import atomic_output, write_text_atomic

from . import distributed
from .data import Augment, SnippetDataset
from .model import DepthPoseModel, batch_losses, terms_to_floats
from .options import Options, dump, parse_options
from .weights_io import load_weights_file, one_line, read_weights_file, refuse_networks, save_weights_file

CHECKPOINT = "checkpoint.pt"
# A smoothness term under this is a flat disparity: every pixel at the sigmoid's bound (the collapse of
# docs/training.md, 2e-8 to 9e-8 there); the runs that learn depth stay above 3e-4.
FLAT_SMOOTHNESS = 1e-5
# options that do not change the result: a checkpoint written under other values of these is resumed
RUNTIME_OPTIONS = {
    "max_steps",
    "log_every",
    "val_every",
    "checkpoint_every",
    "out_dir",
    "num_workers",
    "threads",
    "device",
    "val_caches",
}


class TrainingError(RuntimeError):
    pass


def resolve_precision(name: str, device: torch.device) -> str:
    """fp32 or bf16: ``auto`` is bf16 on CUDA GPUs that support it and on CPUs with bfloat16 matrix units."""
    if name != "auto":
        return name
    if device.type == "cuda":
        return "bf16" if torch.cuda.is_bf16_supported() else "fp32"
    return "bf16" if cpu_has_bf16() else "fp32"


def parameter_groups(model: DepthPoseModel, opts: Options) -> list[dict]:
    """Adam parameter groups: the depth networks, then the pose network (its own learning rate, if set)."""
    depth = [p for n, p in model.named_parameters() if not n.startswith("pose.")]
    groups = [dict(params=depth, base_lr=opts.learning_rate)]
    if model.pose is not None:
        groups.append(dict(params=list(model.pose.parameters()), base_lr=opts.pose_learning_rate or opts.learning_rate))
    return groups


def learning_rate_at(base_lr: float, opts: Options, step: int) -> float:
    """The learning rate of optimizer step ``step`` (0-based): a function of the step only, so resuming is exact."""
    if opts.lr_schedule == "step" and step >= int(0.8 * opts.max_steps):
        return 0.1 * base_lr
    return base_lr


class WeightAverage:
    """Exponential moving average of a model's floating-point state (parameters and batch-norm statistics);
    integer buffers are copied. The decay at update t (0-based) is min(decay, (1 + t) / (10 + t)), so the
    first steps' random weights do not linger in a short run."""

    def __init__(self, model: torch.nn.Module, decay: float):
        self.decay = decay
        self.state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        self.float_keys = [k for k, v in self.state.items() if v.is_floating_point()]
        self.floats = [self.state[k] for k in self.float_keys]
        self.counters = [k for k, v in self.state.items() if not v.is_floating_point()]
        self.updates = 0

    def update(self, model: torch.nn.Module) -> None:
        d = min(self.decay, (1 + self.updates) / (10 + self.updates))
        current = model.state_dict()
        with torch.no_grad():  # the multi-tensor lerp of torch.optim.swa_utils' EMA: 2x a per-tensor loop on CPU
            torch._foreach_lerp_(self.floats, [current[k] for k in self.float_keys], 1.0 - d)
            for k in self.counters:
                self.state[k].copy_(current[k])
        self.updates += 1

    def state_dict(self) -> dict:
        return dict(state=self.state, updates=self.updates)

    def load_state_dict(self, ck: dict) -> None:
        if set(ck["state"]) != set(self.state):
            raise KeyError(f"the weight average has {sorted(set(ck['state']) ^ set(self.state))} unlike the model")
        for k, v in ck["state"].items():
            self.state[k].copy_(v)
        self.updates = int(ck["updates"])

    def swapped_into(self, model: torch.nn.Module) -> dict:
        """Load the average into ``model``; returns the model's own state to restore with load_state_dict."""
        own = {k: v.detach().clone() for k, v in model.state_dict().items()}
        model.load_state_dict(self.state)
        return own


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def collate(items: list[dict]) -> dict:
    out = {}
    for k in items[0]:
        v = [it[k] for it in items]
        out[k] = torch.stack(v) if isinstance(v[0], torch.Tensor) else torch.tensor(v)
    return out


class PlannedBatches(torch.utils.data.Sampler):
    """Index lists for steps start..stop-1; each index carries its epoch as (epoch, index). With ``world``
    processes the global batch is world x batch and process ``rank`` takes its rank-th slice of it."""

    def __init__(self, n: int, batch: int, seed: int, start: int, stop: int, rank: int = 0, world: int = 1):
        self.n, self.batch, self.seed, self.start, self.stop = n, batch, seed, start, stop
        self.rank, self.world = rank, world
        self.per_epoch = n // (batch * world)

    def batch_indices(self, step: int) -> list[tuple[int, int]]:
        epoch, b = divmod(step, self.per_epoch)
        g = torch.Generator().manual_seed(self.seed * 1_000_003 + epoch)
        glob = self.batch * self.world
        perm = torch.randperm(self.n, generator=g)[b * glob : (b + 1) * glob]
        return [(epoch, int(i)) for i in perm[self.rank * self.batch : (self.rank + 1) * self.batch]]

    def __iter__(self):
        for step in range(self.start, self.stop):
            yield self.batch_indices(step)

    def __len__(self):
        return self.stop - self.start


class EpochDataset(torch.utils.data.Dataset):
    """SnippetDataset indexed by (epoch, index) so that DataLoader workers sample matches per epoch."""

    def __init__(self, ds: SnippetDataset):
        self.ds = ds

    def __len__(self):
        return len(self.ds)

    def __getitem__(self, key):
        epoch, k = key
        self.ds.set_epoch(epoch)
        return self.ds[k]


def data_fingerprint(paths) -> str:
    """Identity of the training data: every dataset's name, dtype, shape and bytes and every attribute of each
    cache, in sorted order. The contents, not the file sizes: a cache rebuilt with other weak poses or images
    keeps its size (fixed-size arrays), and a checkpoint trained on it must not be resumed."""
    import h5py

    h = hashlib.sha256()

    def add(name, obj):
        h.update(f"{name}|{sorted((k, str(v)) for k, v in obj.attrs.items())}".encode())
        if isinstance(obj, h5py.Dataset):
            h.update(f"{obj.dtype}|{obj.shape}".encode())
            if obj.dtype.kind == "O":  # variable-length strings: their values, not the pointers
                h.update(repr(obj[()].tolist() if obj.shape else obj[()]).encode())
            elif obj.shape and obj.shape[0] > 0:
                step = max(1, (64 << 20) // max(1, obj[:1].nbytes))  # about 64 MB at a time
                for a in range(0, obj.shape[0], step):
                    h.update(np.ascontiguousarray(obj[a : a + step]).tobytes())
            else:
                h.update(np.asarray(obj[()]).tobytes())

    for p in paths:
        with h5py.File(p, "r") as f:
            add("/", f)
            f.visititems(add)
    return h.hexdigest()[:16]


def code_fingerprint() -> str:
    """Identity of the training code: ``preprocess.utils.code_version`` of this module, i.e. the source of every
    project module a training step imports (evaluation, inference and report are outside it). A checkpoint
    written by other code is not resumed."""
    return code_version("train.trainer")


def save_atomic(obj, path: Path) -> None:
    """``obj`` (tensors, numbers, strings, plain containers) saved under a temporary name, then renamed."""
    save_weights_file(obj, path)


def load_checkpoint(path: Path, opts: Options) -> dict:
    """The checkpoint's dict (``weights_only``); a file that is not a checkpoint is a DataError naming it."""
    ck = load_weights_file(path, "checkpoint")
    if ck.get("variant") != opts.variant or ck.get("num_layers") != opts.num_layers:
        raise TrainingError(
            f"{path}: checkpoint of variant {ck.get('variant')!r} (ResNet-{ck.get('num_layers')}), "
            f"this run is {opts.variant!r} (ResNet-{opts.num_layers}); use another --out-dir"
        )
    return ck


@torch.no_grad()
def validate(model, ds: SnippetDataset, opts: Options, device, max_items: int = 16) -> dict:
    """Mean loss terms over (up to max_items) validation snippets, and the snippet pose error where GT exists."""
    model.eval()
    rows, pose_err = [], []
    idx = np.linspace(0, len(ds) - 1, min(max_items, len(ds))).astype(int)
    for k0 in range(0, len(idx), opts.batch_size):
        batch = {k: v.to(device) for k, v in collate([ds[int(i)] for i in idx[k0 : k0 + opts.batch_size]]).items()}
        _, terms = batch_losses(model, batch, opts)
        rows.append(terms_to_floats(terms))
        if "gt_pose" in batch and model.pose is not None:
            T = model.poses(batch["target"], batch["sources"])
            gt = batch["gt_pose"]
            # translation error after a least-squares scale per snippet (the predicted scale is arbitrary;
            # never negative, so a reversed motion scores as badly as no motion at all)
            tp, tg = T[..., :3, 3], gt[..., :3, 3]
            s = ((tp * tg).sum((1, 2)) / (tp * tp).sum((1, 2)).clamp(min=1e-12)).clamp(min=0)
            pose_err.append((s[:, None, None] * tp - tg).norm(dim=-1).mean(1))
    model.train()
    out = {f"val_{k}": float(np.mean([r[k] for r in rows])) for k in rows[0]}
    if pose_err:
        out["val_pose_translation_m"] = float(torch.cat(pose_err).mean())
    return out


def train(opts: Options, log=print) -> dict:
    """Train (one process, or one of ``torchrun``'s); returns the final step and the last log rows."""
    out = Path(opts.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ctx, ddp_device = distributed.setup(opts.device)
    device = ddp_device or pick_device(opts.device)
    try:
        return _train(opts, out, device, ctx, log)
    finally:
        distributed.teardown(ctx)


def _train(opts: Options, out: Path, device, ctx, log) -> dict:
    trainer = Trainer(opts, out, device, ctx, log)
    trainer.resume()
    return trainer.run()


class Trainer:
    """One training run, split by responsibility as monodepth2's trainer: setup (seeds, data, networks, optimizer)
    in the constructor, then ``resume``, ``make_loader``, ``train_step``, ``log_step``, ``validate_step``,
    ``save_checkpoint`` and ``save_weights``, called in that order by ``run``."""

    def __init__(self, opts: Options, out: Path, device, ctx, log):
        self.opts, self.out, self.device, self.ctx, self.log = opts, out, device, ctx, log
        if opts.threads:
            torch.set_num_threads(opts.threads)
        torch.manual_seed(opts.seed)
        np.random.seed(opts.seed)
        aug = Augment(
            photometric=opts.augment or opts.photometric_augment,
            scale_crop=opts.augment,
            flip=opts.augment or opts.flip,
            yaw_deg=opts.yaw_augment_deg,
            mount_deg=opts.mount_augment_deg,
            stride=opts.stride_augment,
            standstill=opts.standstill_augment,
        )
        self.ds = SnippetDataset(opts.train_caches, opts.num_matches, aug, opts.seed)
        if len(self.ds) < opts.batch_size * ctx.world:
            raise TrainingError(
                f"{len(self.ds)} training snippets, fewer than one batch of {opts.batch_size * ctx.world}"
            )
        self.val = SnippetDataset(opts.val_caches, opts.num_matches, None, opts.seed) if opts.val_caches else None
        self.num_sources = self.ds[0]["sources"].shape[0]
        model = DepthPoseModel(opts, self.num_sources)
        if ctx.world > 1:
            model = distributed.convert_batchnorm(model, device)
        if opts.init_weights:
            self.init = init_networks(model, opts.init_weights, self.num_sources)
            log(f"networks initialised from {opts.init_weights} ({self.init['steps']} steps of its own training)")
        else:
            self.init = None
        self.model = model.to(device)
        self.model.precision = resolve_precision(opts.precision, device)
        log(f"networks run in {self.model.precision} on {device}")
        # fused Adam: one kernel for all parameters (the per-parameter loop was a fifth of a CPU step), and
        # its found_inf flag skips a non-finite step on the device, without a host synchronisation
        self.optim = torch.optim.Adam(
            parameter_groups(self.model, opts), lr=opts.learning_rate, betas=(opts.beta1, opts.beta2), fused=True
        )
        self.average = WeightAverage(self.model, opts.ema_decay) if opts.ema_decay > 0 else None
        self.step = 0
        self.log_rows: list[dict] = []
        self.val_rows: list[dict] = []
        # the initial weights are data of this run: a checkpoint started from other ones is not resumed
        self.fingerprint = data_fingerprint(opts.train_caches) + ("" if self.init is None else self.init["sha256"])
        self.code = code_fingerprint()
        self.ck_path = out / CHECKPOINT
        self.log_path, self.val_path = out / "log.csv", out / "val.csv"

    def resume(self) -> None:
        """Continue from the checkpoint when it was written by this run's settings, data and code; set it aside
        otherwise. Then write options.yaml."""
        opts, out, ck_path = self.opts, self.out, self.ck_path
        if ck_path.exists():
            ck = load_checkpoint(ck_path, opts)
            changed = {k for k, v in opts.to_dict().items() if k not in RUNTIME_OPTIONS and ck["options"].get(k) != v}
            if ck.get("data") != self.fingerprint:
                changed.add("training data")
            if ck.get("code") != self.code:
                changed.add("training code")
            if int(ck["step"]) > opts.max_steps:  # resuming would give weights of more steps than asked for
                changed.add(f"max_steps (the checkpoint is at step {ck['step']})")
            if changed:
                stale = ck_path.with_name(CHECKPOINT + ".stale")
                os.replace(ck_path, stale)
                for name in ("log.csv", "val.csv"):
                    if (out / name).exists():
                        os.replace(out / name, out / (name + ".stale"))
                self.log(f"{sorted(changed)} differ from {ck_path}'s: moved it to {stale.name}, training from scratch")
            else:
                try:
                    self.model.load_state_dict(ck["model"])
                    self.optim.load_state_dict(ck["optimizer"])
                    if self.average is not None:
                        self.average.load_state_dict(ck["average"])
                except (RuntimeError, ValueError, TypeError, KeyError, AttributeError) as err:
                    raise refuse_networks(ck_path, "checkpoint", err) from None
                self.step = int(ck["step"])
                # the CSVs are rewritten from the checkpoint's copy
                self.log_rows, self.val_rows = list(ck.get("log_rows", [])), list(ck.get("val_rows", []))
                self.log(f"resumed from {ck_path} at step {self.step}")
        if self.ctx.main:
            write_text_atomic(out / "options.yaml", dump(opts))

    def make_loader(self):
        """Batches of the remaining steps (their order depends only on the seed and the step)."""
        opts, ctx = self.opts, self.ctx
        sampler = PlannedBatches(
            len(self.ds), opts.batch_size, opts.seed, self.step, opts.max_steps, ctx.rank, ctx.world
        )
        return torch.utils.data.DataLoader(
            EpochDataset(self.ds),
            batch_sampler=sampler,
            num_workers=opts.num_workers,
            collate_fn=collate,
            persistent_workers=False,
        )

    def train_step(self, runner, batch: dict):
        """Forward, backward and one optimizer step. Returns the loss terms (tensors) and the finiteness flag of
        the loss (a tensor on the device: a non-finite loss skips the update without a host synchronisation)."""
        opts, model = self.opts, self.model
        batch = {k: v.to(self.device, non_blocking=True) for k, v in batch.items()}
        loss, terms = runner(batch) if self.ctx.world > 1 else batch_losses(model, batch, opts)
        self.optim.zero_grad(set_to_none=True)
        loss.backward()
        finite = torch.isfinite(loss.detach()).float()
        if self.ctx.world > 1:  # every process must skip and stop together
            torch.distributed.all_reduce(finite, op=torch.distributed.ReduceOp.MIN)
        self.optim.found_inf = 1.0 - finite  # fused Adam leaves weights, moments and step count as they are
        for group in self.optim.param_groups:
            group["lr"] = learning_rate_at(group["base_lr"], opts, self.step)
        self.optim.step()
        if self.average is not None:
            self.average.update(self.model)
        self.step += 1
        return terms, finite

    def log_step(self, terms, t0: float, board) -> dict:
        """A row of the CSV log (and TensorBoard) with every loss term as floats."""
        terms = terms_to_floats(terms)
        self.log_rows.append(dict(step=self.step, seconds=round(time.perf_counter() - t0, 3), **terms))
        if self.flat_disparity_from_step() == self.step:
            self.log(
                f"warning: the disparity is flat at step {self.step} (smoothness {terms['smoothness']:.1e}): "
                "its sigmoid is saturated and the depth no longer learns; another seed or --centre-disparity "
                "(docs/training.md) avoids it"
            )
        if board is not None:
            for k, v in terms.items():
                board.add_scalar(f"train/{k}", v, self.step)
        return terms

    def flat_disparity_from_step(self) -> int | None:
        """The first logged step whose smoothness term says the disparity is flat (``FLAT_SMOOTHNESS``)."""
        return next((r["step"] for r in self.log_rows if r.get("smoothness", 1.0) < FLAT_SMOOTHNESS), None)

    def validate_step(self, board) -> None:
        self.val_rows.append(dict(step=self.step, **validate(self.model, self.val, self.opts, self.device)))
        if board is not None:
            for k, v in self.val_rows[-1].items():
                board.add_scalar(f"val/{k}", v, self.step)

    def save_checkpoint(self) -> None:
        """Weights, optimizer, logs and the identities of settings, data and code, written atomically (rank 0)."""
        if not self.ctx.main:
            distributed.barrier(self.ctx)
            return
        opts = self.opts
        save_atomic(
            dict(
                model=self.model.state_dict(),
                optimizer=self.optim.state_dict(),
                average=None if self.average is None else self.average.state_dict(),
                step=self.step,
                variant=opts.variant,
                num_layers=opts.num_layers,
                options=opts.to_dict(),
                log_rows=self.log_rows,
                val_rows=self.val_rows,
                data=self.fingerprint,
                code=self.code,
            ),
            self.ck_path,
        )
        _write_csv(self.log_path, self.log_rows)
        _write_csv(self.val_path, self.val_rows)
        distributed.barrier(self.ctx)

    def weights(self) -> dict:
        """The networks as weights.pt holds them, with the options and where they were trained."""
        model, device = self.model, self.device
        return dict(
            encoder=model.encoder.state_dict(),
            decoder=model.decoder.state_dict(),
            pose=None if model.pose is None else model.pose.state_dict(),
            options=self.opts.to_dict(),
            num_sources=self.num_sources,
            steps=self.step,
            device=str(device),
            processes=self.ctx.world,
            image_size=(self.ds.meta[0]["size"][1], self.ds.meta[0]["size"][0]),  # (width, height) of the caches
            device_name=torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu",
        )

    def save_weights(self) -> None:
        """weights.pt: the networks (the weight average where ``ema_decay`` is set, the last step's weights then
        in weights_raw.pt), the options and where they were trained (rank 0)."""
        if self.ctx.main:  # the loop checkpointed the last step (or the run resumed at max_steps from that checkpoint)
            _write_csv(self.log_path, self.log_rows)
            _write_csv(self.val_path, self.val_rows)
            if self.average is None:
                save_atomic(self.weights(), self.out / "weights.pt")
            else:
                save_atomic(self.weights(), self.out / "weights_raw.pt")
                own = self.average.swapped_into(self.model)
                save_atomic(self.weights(), self.out / "weights.pt")
                self.model.load_state_dict(own)
        distributed.barrier(self.ctx)

    def _board(self):
        if not self.ctx.main:
            return None
        try:  # TensorBoard when installed (pip install tensorboard); the CSV log is always written
            from torch.utils.tensorboard import SummaryWriter

            return SummaryWriter(str(self.out / "tensorboard"))
        except ImportError:
            return None

    def run(self) -> dict:
        from tqdm import tqdm

        opts, ctx = self.opts, self.ctx
        runner = self.model
        if ctx.world > 1:
            runner = torch.nn.parallel.DistributedDataParallel(
                self.model, device_ids=[self.device.index] if self.device.type == "cuda" else None
            )
        loader = self.make_loader()
        start_step = self.step
        board = self._board()
        bar = tqdm(
            total=opts.max_steps,
            initial=self.step,
            desc=f"train {opts.variant}",
            disable=None if ctx.main else True,
            mininterval=2.0,
        )
        t0 = time.perf_counter()
        all_finite = None  # minimum of the steps' finiteness flags since the start, on the device
        for batch in loader:
            terms, finite = self.train_step(runner, batch)
            all_finite = finite if all_finite is None else torch.minimum(all_finite, finite)
            step = self.step
            log_now = step % opts.log_every == 0 or step == opts.max_steps
            checkpoint_now = step % opts.checkpoint_every == 0 or step == opts.max_steps
            if (log_now or checkpoint_now) and all_finite.item() < 1.0:
                raise TrainingError(
                    f"a loss between steps {max(start_step, step - opts.log_every)} and {step} is "
                    f"not finite (terms {terms_to_floats(terms)}); the last good checkpoint "
                    f"{self.ck_path if self.ck_path.exists() else '(none yet)'} is kept"
                )
            if log_now:
                terms = self.log_step(terms, t0, board)
            if (
                ctx.main
                and self.val is not None
                and ((opts.val_every and step % opts.val_every == 0) or step == opts.max_steps)
            ):
                self.validate_step(board)
                bar.set_postfix(
                    {k: f"{v:.4g}" for k, v in terms.items() if k in ("total", "photometric", "geometric_px")}
                )
            bar.update(1)
            if checkpoint_now:
                self.save_checkpoint()
        bar.close()
        if board is not None:
            board.close()
        if self.step < opts.max_steps:
            raise TrainingError(f"stopped at step {self.step} of {opts.max_steps}")
        self.save_weights()
        return dict(
            step=self.step,
            last=self.log_rows[-1] if self.log_rows else {},
            flat_disparity_from_step=self.flat_disparity_from_step(),
            val=self.val_rows[-1] if self.val_rows else {},
        )


def _write_csv(path: Path, rows: list[dict]) -> None:
    if not rows:
        return
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with atomic_output(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow(r)


def load_networks(model: DepthPoseModel, w: dict) -> None:
    """The encoder, decoder and pose network of a weights.pt's dict ``w`` into ``model`` (strict); a pose network
    present in one and not the other, or a tensor that does not fit, raises."""
    pose = w.get("pose")
    if (pose is None) != (model.pose is None):
        raise ValueError(f"a pose network {'missing' if pose is None else 'present'} for variant {model.opts.variant}")
    model.encoder.load_state_dict(w["encoder"])
    model.decoder.load_state_dict(w["decoder"])
    if pose is not None:
        model.pose.load_state_dict(pose)


def init_networks(model: DepthPoseModel, weights_path, num_sources: int) -> dict:
    """Load the networks of ``weights_path`` (a weights.pt, read with ``weights_only``) into ``model``: they must
    be the same networks (variant's pose network, ResNet depth, number of sources); the image size may differ.
    Returns the file's sha256 (16 hex digits) and its training steps; anything else is a DataError naming the
    file."""
    w, sha256 = read_weights_file(weights_path, "weights")
    try:
        theirs = w.get("num_sources", 2)
        if theirs != num_sources:
            raise ValueError(f"{theirs} source frames, this run has {num_sources}")
        layers = w["options"].get("num_layers")
        if layers != model.opts.num_layers:
            raise ValueError(f"a ResNet-{layers} encoder, this run's is ResNet-{model.opts.num_layers}")
        load_networks(model, w)
        steps = int(w.get("steps", 0))
    except (RuntimeError, ValueError, TypeError, KeyError, AttributeError) as err:
        raise DataError(weights_path, f"init_weights: its networks do not fit this run's ({one_line(err)})") from None
    return dict(sha256=sha256[:16], steps=steps)


def load_model(weights_path, device="cpu") -> DepthPoseModel:
    """The trained networks from ``weights.pt`` (options saved beside them), in eval mode; ``model.opts`` and
    ``model.num_sources`` are the run's. A file that is not a weights.pt of this project (checked with
    ``weights_only`` before anything in it is used) is a DataError naming it."""
    w = load_weights_file(weights_path, "weights", map_location=device)
    try:
        opts = Options.from_dict(w["options"])
        num_sources = w.get("num_sources", 2)
        if isinstance(num_sources, bool) or not isinstance(num_sources, int) or num_sources < 1:
            raise ValueError(f"num_sources {num_sources!r}")
        model = DepthPoseModel(opts, num_sources)
        load_networks(model, w)
        size = w.get("image_size")  # (width, height) of the training caches; absent in older weights
        if size is not None and not (
            isinstance(size, (list, tuple)) and len(size) == 2 and all(isinstance(v, int) and v > 0 for v in size)
        ):
            raise ValueError(f"image_size {size!r}")
    except (RuntimeError, ValueError, TypeError, KeyError, AttributeError) as err:
        raise refuse_networks(weights_path, "weights", err) from None
    model.image_size = None if size is None else tuple(size)
    return model.to(device).eval()


@cli_entry
def main(argv=None):
    opts = parse_options(argv)
    if not opts.train_caches:
        raise DataError("--train-caches", "missing: the train_cache.h5 files of the train split (flag or --config)")
    try:
        res = train(opts, log=lambda m: print(m, file=sys.stderr))
    except TrainingError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    print(f"trained {opts.variant} for {res['step']} steps: {res['last']}", file=sys.stderr)


if __name__ == "__main__":
    main()
