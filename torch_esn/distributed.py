r"""Readouts fitted across processes and machines with ``torch.distributed``.

A readout's sufficient statistics are sums over rows, so a fit over rows spread across P
processes is an all-reduce of each process's statistics,

.. math:: G = \sum_p G_p, \qquad X = \sum_p X_p,

after which every process solves the same system. Works on any process group: gloo on
CPUs, NCCL on GPUs, launched by ``torchrun`` on one machine or several
(``examples/distributed_fit.py``).
"""

from __future__ import annotations

import torch
import torch.distributed as dist

from .readout import Readout
from .statistics import RidgeStatistics


def _tensors(stats) -> list[torch.Tensor]:
    return [getattr(stats, name) for name in ("gram", "cross", "target_power", "count")]


def all_reduce_statistics(stats: RidgeStatistics, group=None) -> RidgeStatistics:
    """Sum ``stats`` over the processes of ``group`` (the default group when None), in
    place, and return it: every process then holds the statistics of all rows. The
    statistics must have the same shapes on every process (the same features, outputs
    and instances)."""
    if not dist.is_available() or not dist.is_initialized():
        raise RuntimeError(
            "all_reduce_statistics needs an initialised process group "
            "(torch.distributed.init_process_group, e.g. under torchrun)"
        )
    if not isinstance(stats, RidgeStatistics):
        raise TypeError(f"stats must be RidgeStatistics, got {type(stats).__name__}")
    shapes = torch.tensor(
        [d for t in _tensors(stats) for d in (t.ndim, *t.shape)], dtype=torch.int64
    )
    gathered = [torch.zeros_like(shapes) for _ in range(dist.get_world_size(group))]
    dist.all_gather(gathered, _to_backend(shapes, group), group=group)
    if any(not torch.equal(g.cpu(), shapes) for g in gathered):
        raise ValueError(
            "the processes hold statistics of different shapes (other features, outputs or "
            "instances); every process must harvest the same problem"
        )
    for tensor in _tensors(stats):
        moved = _to_backend(tensor, group)
        dist.all_reduce(moved, op=dist.ReduceOp.SUM, group=group)
        if moved is not tensor:
            tensor.copy_(moved)
    return stats


def fit_distributed(
    readout: Readout,
    z: torch.Tensor,
    y: torch.Tensor,
    *,
    ridge: float | None = None,
    standardize: bool = False,
    sample_weight: torch.Tensor | None = None,
    group=None,
) -> Readout:
    """Fit ``readout`` on the rows of every process: each passes its own rows ``z``, ``y``
    (as :meth:`Readout.fit` takes them), the statistics are all-reduced and every process
    solves the same system, so all end with the same readout; returns it."""
    stats = all_reduce_statistics(readout.statistics(z, y, sample_weight), group)
    return readout.fit_statistics(stats, ridge=ridge, standardize=standardize)


def _to_backend(tensor: torch.Tensor, group) -> torch.Tensor:
    """NCCL reduces CUDA tensors only: a CPU tensor goes to this process's GPU and back."""
    if dist.get_backend(group) == "nccl" and tensor.device.type != "cuda":
        return tensor.to(torch.device("cuda", torch.cuda.current_device()))
    return tensor
