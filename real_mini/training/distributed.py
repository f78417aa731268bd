"""``torchrun`` support: join the process group, share what rank 0 computed."""

from __future__ import annotations

import os

import torch


def distributed_setup(device: str) -> tuple[int, int]:
    """(rank, world size); joins the process group when launched by ``torchrun``.

    gloo on CPU (tested with 2 processes), NCCL on CUDA devices.
    """
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    if world_size == 1:
        return 0, 1
    import torch.distributed as dist

    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.startswith("cuda") else "gloo")
    return dist.get_rank(), world_size


def broadcast_from_rank0(value: torch.Tensor | None, device: str) -> torch.Tensor | None:
    """``value`` as rank 0 computed it, on every rank of a ``torchrun`` launch.

    Fitted from a forward pass: on CUDA two ranks may land a grid step apart, and
    their pseudo labels would then disagree. Every rank must agree on None.
    """
    import torch.distributed as dist

    if value is None or not dist.is_available() or not dist.is_initialized():
        return value
    t = value.to(device).contiguous()
    dist.broadcast(t, 0)
    return t.cpu()
