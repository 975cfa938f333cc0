"""Argument validation that names the argument, what it got and what it needs.

Shared by :mod:`torch_esn` and the packages built on it (:mod:`rl`, :mod:`timeseries`):
each check returns the value it accepted or raises a ``ValueError``/``TypeError`` saying
which argument was wrong, what it got and what it needs.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence

import torch


def positive_int(name: str, value: object) -> int:
    """``value`` as an int if it is a positive integer (numpy's too, not a bool)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value <= 0:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def non_negative_int(name: str, value: object) -> int:
    """``value`` as an int if it is a non-negative integer (numpy's too, not a bool)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    return int(value)


def seeds(name: str, value: object, count: int) -> list[int]:
    """``count`` seeds from an integer s (s, s + 1, …; numpy's integers too) or from a
    sequence of ``count`` integers; a clear error for anything else (floats are refused,
    not truncated: [1.7, 1.2] would be two equal seeds)."""

    def integer(v) -> bool:
        return isinstance(v, numbers.Integral) and not isinstance(v, bool)

    if integer(value):
        return [int(value) + k for k in range(count)]
    if isinstance(value, torch.Tensor):
        value = value.tolist() if value.dim() == 1 else None
    if hasattr(value, "__len__") and not isinstance(value, str | bytes) and len(value) == count:
        items = list(value)
        if all(integer(v) for v in items):
            return [int(v) for v in items]
    raise ValueError(f"{name} must be an integer or {count} integers, got {value!r}")


def density(name: str, value: object) -> float:
    if not isinstance(value, (int, float)) or not (0.0 < float(value) <= 1.0):
        raise ValueError(f"{name} must be a number in (0, 1], got {value!r}")
    return float(value)


def finite_number(
    name: str, value: object, *, minimum: float | None = None, maximum: float | None = None
) -> float:
    """``value`` as a float if it is a finite real number (numpy's too, not a bool) within
    [``minimum``, ``maximum``]."""
    if (
        isinstance(value, bool)
        or not isinstance(value, numbers.Real)
        or not math.isfinite(float(value))
    ):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if minimum is not None and value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value!r}")
    if maximum is not None and value > maximum:
        raise ValueError(f"{name} must be <= {maximum}, got {value!r}")
    return float(value)


def choice(name: str, value: object, options: Sequence[str]) -> str:
    if value not in options:
        raise ValueError(f"{name} must be one of {list(options)}, got {value!r}")
    return value  # type: ignore[return-value]


def per_instance(
    name: str, value: object, instances: int, *, minimum: float | None = None
) -> torch.Tensor:
    """A scalar, or one value per instance, as a float64 tensor of shape (instances,)."""
    if isinstance(value, torch.Tensor):
        values = value.detach().to("cpu", torch.float64).flatten()
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        values = torch.tensor([float(value)], dtype=torch.float64)
    elif isinstance(value, Sequence) and not isinstance(value, str):
        try:
            values = torch.tensor([float(v) for v in value], dtype=torch.float64)
        except (TypeError, ValueError):
            raise ValueError(
                f"{name} must be a number or a sequence of {instances} numbers, got {value!r}"
            ) from None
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
    if minimum is not None and bool((values < minimum).any()):
        raise ValueError(f"{name} must be >= {minimum}, got {_short(values)}")
    return values


def leaky_coefficients(leak_rate: torch.Tensor, decay: torch.Tensor) -> None:
    """The leaky update x ← (1 − aλ) x + λ tanh(·) is a contraction of the old state only for
    λ in (0, 1] and a·λ in (0, 1]: otherwise states oscillate, stay 0 or blow up."""
    if bool(((leak_rate <= 0) | (leak_rate > 1)).any()):
        raise ValueError(
            f"leak_rate (λ, or dt / time_constant) must lie in (0, 1], got {_short(leak_rate)}"
        )
    if bool((decay <= 0).any()):
        raise ValueError(f"decay must be positive, got {_short(decay)}")
    product = decay * leak_rate
    if bool((product > 1).any()):
        raise ValueError(
            "decay · leak_rate must be at most 1 (the retention 1 − decay · leak_rate of the "
            f"previous state must lie in [0, 1)), got {_short(product)}"
        )


def short(values: torch.Tensor) -> str:
    """One value if all are equal, else the first few: for messages and reprs."""
    return _short(values)


def _short(values: torch.Tensor) -> str:
    items = values.tolist()
    return str(items[0]) if len(set(items)) == 1 else str(items[:8])


def floating_dtype(name: str, value: object) -> torch.dtype:
    if not isinstance(value, torch.dtype) or not value.is_floating_point:
        raise TypeError(f"{name} must be a floating-point torch.dtype, got {value!r}")
    return value


def device(name: str, value: object) -> torch.device:
    """A torch.device that this build of torch can allocate on."""
    try:
        dev = torch.device("cpu" if value is None else value)
    except (RuntimeError, TypeError):
        raise ValueError(f"{name} must name a torch device, got {value!r}") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(
            f"{name}={value!r}, but this build of torch has no usable CUDA device "
            f"(torch {torch.__version__}); use device='cpu'"
        )
    return dev


def mask(name: str, value: object, size: int) -> torch.Tensor:
    """A (size,) bool tensor."""
    if not isinstance(value, torch.Tensor) or value.dtype != torch.bool or value.shape != (size,):
        got = (
            f"{value.dtype} of shape {tuple(value.shape)}"
            if isinstance(value, torch.Tensor)
            else type(value).__name__
        )
        raise ValueError(f"{name} must be a bool tensor of shape ({size},), got {got}")
    return value


def indices(name: str, value: object, size: int, upper: int) -> torch.Tensor:
    """A (size,) int64 tensor of values in [0, upper)."""
    if not isinstance(value, torch.Tensor) or value.shape != (size,) or value.dtype != torch.int64:
        got = (
            f"{value.dtype} of shape {tuple(value.shape)}"
            if isinstance(value, torch.Tensor)
            else type(value).__name__
        )
        raise ValueError(f"{name} must be an int64 tensor of shape ({size},), got {got}")
    if size and not (0 <= int(value.min()) and int(value.max()) < upper):
        raise ValueError(
            f"{name} must lie in [0, {upper}), got values {int(value.min())}…{int(value.max())}"
        )
    return value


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

    NaN and ±inf propagate into a sum; only when the sum is not finite (which huge finite
    values could also cause) is the exact element-wise check run. The sum is taken in the
    value's own dtype: a float32 sum converted to float64 on the way runs at a tenth of the
    speed (0.33 s for an Acrobot refit's 60M float32 rows).
    """
    if not value.is_floating_point() or value.numel() == 0:
        return True
    if bool(torch.isfinite(value.sum())):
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


def instance_rows(
    name: str, value: object, instances: int, features: int, like: torch.Tensor
) -> tuple[torch.Tensor, torch.Size]:
    """An evaluation input (B, ..., F) as (E, rows, F) per instance (element b of a batch
    B = k·E belongs to instance b // k; with one instance every row does), and the leading
    shape to restore. Non-finite values pass: evaluation maps NaN to NaN."""
    value = tensor(name, value, ndim=(1, 2, 3, 4), last=features, like=like, finite=False)
    if instances == 1:
        return value.reshape(1, -1, features), value.shape[:-1]
    if value.ndim < 2:
        raise ValueError(
            f"{name} must have a leading batch dimension of a multiple of {instances} (one "
            f"per instance), got shape {tuple(value.shape)}"
        )
    batch_for_instances(name, value.shape[0], instances)
    return value.reshape(instances, -1, features), value.shape[:-1]


def fitted(module: object, name: str) -> None:
    """Raise unless ``module.fitted`` (a bool buffer set by ``fit``) is true."""
    if not bool(module.fitted):
        raise RuntimeError(f"{name} is not fitted: call fit (or load a fitted state) first")


def leak_rate(leak_rate, time_constant, dt):
    """λ from ``leak_rate`` or from the thesis's ``time_constant`` C and ``dt`` (λ = Δt / C)."""
    if time_constant is None:
        if dt is not None:
            raise ValueError("dt is only used with time_constant; give leak_rate instead")
        return 1.0 if leak_rate is None else leak_rate
    if leak_rate is not None:
        raise ValueError("give either leak_rate or time_constant (with dt), not both")
    time_constant = finite_number("time_constant", time_constant)
    if time_constant <= 0:
        raise ValueError(f"time_constant must be positive, got {time_constant}")
    dt = finite_number("dt", 1.0 if dt is None else dt)
    if dt <= 0:
        raise ValueError(f"dt must be positive, got {dt}")
    return dt / time_constant


def feedback(value, leading: tuple, size: int, like: torch.Tensor) -> torch.Tensor | None:
    """A reservoir's fed-back outputs: None where it has ``feedback_size=0`` (and none may be
    given), else required, with ``leading`` dimensions like u's and ``size`` last."""
    if size == 0:
        if value is not None:
            raise ValueError("feedback was given but the reservoir has feedback_size=0")
        return None
    if value is None:
        raise ValueError(f"feedback is required: the reservoir has feedback_size={size}")
    value = tensor("feedback", value, ndim=len(leading) + 1, last=size, like=like)
    if value.shape[:-1] != leading:
        raise ValueError(
            f"feedback must have leading shape {tuple(leading)} like u, got {tuple(value.shape)}"
        )
    return value


def state(name: str, value, batch: int, size: int, like: torch.Tensor) -> torch.Tensor:
    """A (B, N) reservoir state beside u of batch size ``batch``."""
    value = tensor(name, value, ndim=2, last=size, like=like)
    if value.shape[0] != batch:
        raise ValueError(f"{name} has batch size {value.shape[0]} but u has {batch}")
    return value
