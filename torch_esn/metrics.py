"""Prediction error measures. All reduce over the time axis (dim −2) and the output axis.

Shapes: ``prediction`` and ``target`` (..., T, O); results have the leading shape (...).
"""

from __future__ import annotations

import torch


def _check(prediction: torch.Tensor, target: torch.Tensor) -> None:
    if prediction.shape != target.shape:
        raise ValueError(
            f"prediction and target must have the same shape, got {tuple(prediction.shape)} "
            f"and {tuple(target.shape)}"
        )
    if prediction.ndim < 2:
        raise ValueError(f"expected (..., T, O) tensors, got shape {tuple(prediction.shape)}")


def mse(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    r"""Mean squared error :math:`\frac{1}{TO}\sum_{t,o} (\hat y_{t,o} - y_{t,o})^2`."""
    _check(prediction, target)
    return (prediction - target).square().mean(dim=(-2, -1))


def nrmse(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    r"""Root mean squared error normalised by the target's standard deviation,

    .. math:: \mathrm{NRMSE} = \sqrt{\frac{\sum_{t,o}(\hat y_{t,o}-y_{t,o})^2}
                                       {\sum_{t,o}(y_{t,o}-\bar y_o)^2}}

    with :math:`\bar y_o` the mean over time of output o (Jaeger & Haas 2004 use this
    form; its square is the MSE divided by the target variance). 0 is perfect, 1 is as good
    as predicting the mean.
    """
    _check(prediction, target)
    error = (prediction - target).square().sum(dim=(-2, -1))
    spread = (target - target.mean(dim=-2, keepdim=True)).square().sum(dim=(-2, -1))
    return (error / spread).sqrt()


def valid_steps(
    prediction: torch.Tensor,
    target: torch.Tensor,
    threshold: float,
    *,
    normalize: bool = False,
) -> torch.Tensor:
    r"""Number of leading steps whose error stays at or below ``threshold``.

    The error at step t is the squared error :math:`\|\hat y_t - y_t\|^2` summed over
    outputs or, with ``normalize=True``, the normalised error
    :math:`\|\hat y_t - y_t\| / \sqrt{\langle \|y - \bar y\|^2 \rangle_t}` (the valid-time
    measure of Pathak et al. 2018). A non-finite error counts as exceeding. Returns an
    int64 tensor of the leading shape: T when the error never exceeds the threshold.
    """
    _check(prediction, target)
    error = (prediction - target).square().sum(-1)
    if normalize:
        scale = (target - target.mean(dim=-2, keepdim=True)).square().sum(-1).mean(-1, keepdim=True)
        error = (error / scale).sqrt()
    exceeded = ~(error <= threshold)  # NaN (a diverged prediction) counts as exceeded
    steps = exceeded.shape[-1]
    never = torch.full(exceeded.shape[:-1], steps, dtype=torch.int64, device=exceeded.device)
    return torch.where(exceeded.any(-1), exceeded.to(torch.int8).argmax(-1), never)
