"""Argument validation that names the argument, what it got and what it needs."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch


def positive_int(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return value


def non_negative_int(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    return value


def density(name: str, value: object) -> float:
    if not isinstance(value, (int, float)) or not (0.0 < float(value) <= 1.0):
        raise ValueError(f"{name} must be a number in (0, 1], got {value!r}")
    return float(value)


def finite_number(name: str, value: object, *, minimum: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if minimum is not None and value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value!r}")
    return float(value)


def choice(name: str, value: object, options: Sequence[str]) -> str:
    if value not in options:
        raise ValueError(f"{name} must be one of {list(options)}, got {value!r}")
    return value  # type: ignore[return-value]


def per_instance(name: str, value: object, instances: int) -> torch.Tensor:
    """A scalar, or one value per instance, as a float64 tensor of shape (instances,)."""
    if isinstance(value, torch.Tensor):
        values = value.detach().to(torch.float64).flatten()
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        values = torch.tensor([float(value)], dtype=torch.float64)
    elif isinstance(value, Sequence) and not isinstance(value, str):
        values = torch.tensor([float(v) for v in value], dtype=torch.float64)
    else:
        raise ValueError(
            f"{name} must be a number or a sequence of {instances} numbers, got {value!r}"
        )
    if values.numel() == 1:
        values = values.expand(instances).clone()
    if values.numel() != instances:
        raise ValueError(
            f"{name} must be a number or have one value per instance ({instances}), "
            f"got {values.numel()} values"
        )
    if not torch.isfinite(values).all():
        raise ValueError(f"{name} must be finite, got {values.tolist()}")
    return values


def tensor(
    name: str,
    value: object,
    *,
    ndim: int | tuple[int, ...],
    last: int | None = None,
    like: torch.Tensor | None = None,
    finite: bool = True,
) -> torch.Tensor:
    """Check a tensor argument's type, rank, trailing size, device, dtype and finiteness."""
    if not isinstance(value, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(value).__name__}")
    ranks = (ndim,) if isinstance(ndim, int) else ndim
    if value.ndim not in ranks:
        raise ValueError(
            f"{name} must have {' or '.join(map(str, ranks))} dimensions, "
            f"got shape {tuple(value.shape)}"
        )
    if last is not None and value.shape[-1] != last:
        raise ValueError(
            f"{name} must have size {last} in its last dimension, got shape {tuple(value.shape)}"
        )
    if like is not None:
        if value.device != like.device:
            raise ValueError(
                f"{name} is on {value.device} but the module is on {like.device}; "
                f"move it with .to({str(like.device)!r})"
            )
        if value.dtype != like.dtype:
            raise ValueError(
                f"{name} has dtype {value.dtype} but the module has dtype {like.dtype}; "
                f"convert one of them with .to({like.dtype})"
            )
    if finite and not all_finite(value):
        raise ValueError(f"{name} contains NaN or infinite values")
    return value


def all_finite(value: torch.Tensor) -> bool:
    """Whether every entry is finite, at the cost of one reduction for the common case.

    NaN and ±inf propagate into a float64 sum; only when the sum is not finite (which huge
    finite values could also cause) is the exact element-wise check run.
    """
    if not value.is_floating_point() or value.numel() == 0:
        return True
    if bool(torch.isfinite(value.sum(dtype=torch.float64))):
        return True
    return bool(torch.isfinite(value).all())


def batch_for_instances(name: str, batch: int, instances: int) -> None:
    """E instances serve a batch of B = k·E elements: element b uses instance b // k."""
    if instances > 1 and (batch == 0 or batch % instances):
        raise ValueError(
            f"{name} has batch size {batch}, but the module holds {instances} independent "
            f"instances and element b uses instance b // (B / {instances}): the batch size "
            f"must be a multiple of {instances}"
        )
