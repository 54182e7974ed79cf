"""Multi-process training with DistributedDataParallel (``torchrun``), on GPUs (NCCL) or CPUs (gloo).

``torchrun --nproc_per_node N -m train.trainer ...`` runs N processes; each takes ``batch_size`` snippets of
every global batch of N x batch_size, so N processes train like one process with an N times larger batch
(tested with two CPU processes). Batch normalisation is synchronised across processes: torch's SyncBatchNorm on
CUDA, and ``CPUSyncBatchNorm`` below on CPU (torch's needs a GPU), which all-reduces the batch sums with
autograd, so the gradients are those of the whole batch. Only rank 0 writes checkpoints, logs and weights.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch import nn


@dataclass
class Context:
    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0


def setup(device_name: str) -> tuple[Context, torch.device | None]:
    """Initialise the process group when launched by torchrun (WORLD_SIZE > 1); returns the context and, for
    CUDA, this process's device."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Context(), None
    ctx = Context(int(os.environ["RANK"]), world, int(os.environ.get("LOCAL_RANK", "0")))
    use_cuda = torch.cuda.is_available() and device_name in ("auto", "cuda")
    dist.init_process_group("nccl" if use_cuda else "gloo")
    if use_cuda:
        torch.cuda.set_device(ctx.local_rank)
        return ctx, torch.device("cuda", ctx.local_rank)
    return ctx, torch.device("cpu")


def barrier(ctx: Context) -> None:
    if ctx.world > 1:
        dist.barrier()


def teardown(ctx: Context) -> None:
    if ctx.world > 1:
        dist.destroy_process_group()


class CPUSyncBatchNorm(nn.BatchNorm2d):
    """BatchNorm2d whose training statistics cover the batch of all processes (gloo; CPU tensors)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or not dist.is_initialized() or dist.get_world_size() == 1:
            return super().forward(x)
        from torch.distributed.nn.functional import all_reduce

        n = torch.tensor(float(x.shape[0] * x.shape[2] * x.shape[3]), dtype=x.dtype)
        stats = torch.cat([x.sum((0, 2, 3)), (x * x).sum((0, 2, 3)), n.view(1)])
        stats = all_reduce(stats)  # differentiable sum over processes
        c = x.shape[1]
        count = stats[2 * c]
        mean = stats[:c] / count
        var = stats[c : 2 * c] / count - mean * mean
        with torch.no_grad():
            self.num_batches_tracked += 1
            m = self.momentum
            self.running_mean.mul_(1 - m).add_(m * mean.detach())
            self.running_var.mul_(1 - m).add_(m * var.detach() * count / (count - 1))
        y = (x - mean[None, :, None, None]) / torch.sqrt(var[None, :, None, None] + self.eps)
        return y * self.weight[None, :, None, None] + self.bias[None, :, None, None]


def convert_batchnorm(module: nn.Module, device: torch.device) -> nn.Module:
    """Synchronised batch norm for multi-process training (state dicts stay compatible with BatchNorm2d)."""
    if device.type == "cuda":
        return nn.SyncBatchNorm.convert_sync_batchnorm(module)
    for name, child in module.named_children():
        if isinstance(child, nn.BatchNorm2d) and not isinstance(child, CPUSyncBatchNorm):
            new = CPUSyncBatchNorm(
                child.num_features, child.eps, child.momentum, child.affine, child.track_running_stats
            )
            new.load_state_dict(child.state_dict())
            setattr(module, name, new)
        else:
            convert_batchnorm(child, device)
    return module
