"""Multi-GPU / multi-node training through ``torchrun`` and PyTorch DDP.

Launch with e.g. ``torchrun --nproc_per_node 4 -m cass train ...``; torchrun sets
``RANK``, ``WORLD_SIZE`` and ``LOCAL_RANK``, and :func:`init` joins the process group
(NCCL on CUDA, gloo on CPU). A single process without those variables runs undistributed.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist

__all__ = ["DistInfo", "init", "shutdown", "all_reduce_mean", "parameter_spread"]


@dataclass(frozen=True)
class DistInfo:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def enabled(self) -> bool:
        return self.world_size > 1


def init(device: torch.device) -> DistInfo:
    """Join the process group when launched by torchrun; otherwise a 1-process DistInfo."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    if not dist.is_initialized():
        backend = "nccl" if device.type == "cuda" else "gloo"
        dist.init_process_group(backend=backend)
    return DistInfo(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", 0)))


def shutdown() -> None:
    """Leave the process group once every rank has got here.

    Without the barrier, a rank that finishes first (rank 0 still writes ``model.pt``) tears
    down its gloo transport under the other's feet: the likely cause of the one fresh-clone
    test run (of seven) in which a rank ended in ``terminate called without an active
    exception`` (SIGABRT).
    """
    if dist.is_available() and dist.is_initialized():
        dist.barrier()
        dist.destroy_process_group()


def all_reduce_mean(value: torch.Tensor, info: DistInfo) -> torch.Tensor:
    """Mean of a tensor over all ranks (identity when undistributed)."""
    if not info.enabled:
        return value
    value = value.detach().clone()
    dist.all_reduce(value, op=dist.ReduceOp.SUM)
    return value / info.world_size


def parameter_spread(model: torch.nn.Module, info: DistInfo) -> float:
    """Largest difference of any parameter between ranks (0 when replicas are in sync)."""
    if not info.enabled:
        return 0.0
    flat = torch.cat([p.detach().float().reshape(-1) for p in model.parameters()])
    hi, lo = flat.clone(), flat.clone()
    dist.all_reduce(hi, op=dist.ReduceOp.MAX)
    dist.all_reduce(lo, op=dist.ReduceOp.MIN)
    return float((hi - lo).abs().max())
