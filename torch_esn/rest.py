r"""The fixed point of a reservoir under a constant input (its "rest state").

.. math:: x^* = (1 - a\lambda)\,x^* + \lambda \tanh\big(W_{ih}[u, b] + W_{hh} x^*\big)

It starts from the fixed point of the linearised update (tanh z ≈ z),
(aI − W_hh)⁻¹ W_ih[u, b], clipped into the box ±1/a every fixed point lies in (that start
leaves it where tanh saturates, and by far where aI − W_hh is near singular: spectral radius
near the decay; a NaN or inf start is the zero state). It refines it with ``iterations``
steps of the update itself, then, with a ``tolerance``, with more steps until a step moves a
state by at most ``tolerance`` (max-norm; each state stops on its own, so a result does not
depend on the rows beside it), up to ``max_iterations`` in all, with a RuntimeWarning for
states still moving. Each step shrinks the error by about 1 − λ(a − ρ(W_hh)·tanh′). The
start is a constant for autograd. See :meth:`torch_esn.Reservoir.rest_state`.
"""

from __future__ import annotations

import warnings

import torch
from torch import nn

from . import checks


def rest_state(
    reservoir: nn.Module,
    u: torch.Tensor,
    *,
    instances: torch.Tensor | None = None,
    iterations: int = 30,
    tolerance: float | None = None,
    max_iterations: int = 10_000,
) -> torch.Tensor:
    """(B, N) fixed points of ``reservoir`` (a :class:`torch_esn.Reservoir`, which calls
    this; imported by neither) for inputs ``u`` (B, M); see :meth:`Reservoir.rest_state`."""
    if reservoir.feedback_size:
        raise ValueError("rest_state needs a reservoir without output feedback")
    iterations = checks.non_negative_int("iterations", iterations)
    max_iterations = checks.non_negative_int("max_iterations", max_iterations)
    if max_iterations < iterations:
        raise ValueError(
            f"max_iterations must be at least iterations ({iterations}), got {max_iterations}"
        )
    if tolerance is not None:
        tolerance = checks.finite_number("tolerance", tolerance, minimum=0.0)
    M = reservoir.input_size
    u = checks.tensor("u", u, ndim=2, last=M, like=reservoir.recurrent_basis)
    if instances is not None:  # one "instance" per row: the rows' own weights, gathered
        instances = checks.indices("instances", instances, u.shape[0], reservoir.instances)
        E, k = len(instances), 1
    else:
        checks.batch_for_instances("u", u.shape[0], reservoir.instances)
        E, k = reservoir.instances, u.shape[0] // reservoir.instances

    def select(t: torch.Tensor) -> torch.Tensor:
        return t if instances is None else t.index_select(0, instances)

    operator = reservoir.operator(live=False)  # the cached weights and (aI − W)⁻¹
    live = reservoir._needs_grad(u)
    w_in = select(reservoir.weight_ih)  # (E, N, M')
    drive = torch.bmm(u.reshape(E, k, -1), w_in[..., :M].mT)  # (E, k, N)
    if reservoir.input_bias is not None:
        bias = select(reservoir.input_bias)[:, None]  # (E, 1)
        drive = drive + (bias * w_in[..., M]).unsqueeze(1)
    x = torch.bmm(drive.detach(), select(operator.linear_rest()).mT)
    # Every fixed point lies within ±1/a (|tanh| < 1, x* = tanh(·)/a). The linearised start
    # leaves that box where tanh saturates, and by far (1e4 and more) where aI − W_hh is
    # near singular: it is clipped into the box (a NaN or inf start is the zero state).
    bound = (1.0 / select(reservoir.decay))[:, None, None]
    x = torch.where(torch.isfinite(x), x, 0.0)
    x = torch.minimum(torch.maximum(x, -bound), bound)
    weight_t = select(reservoir.weight_hh if live else operator.weight).mT
    if not live and operator.plain:  # every instance: x ← tanh(·)

        def update(x: torch.Tensor) -> torch.Tensor:
            return torch.baddbmm(drive, x, weight_t).tanh_()
    else:
        retention = select(reservoir.retention)[:, None, None]
        rate = select(reservoir.leak_rate)[:, None, None]

        def update(x: torch.Tensor) -> torch.Tensor:
            return retention * x + rate * torch.tanh(torch.baddbmm(drive, x, weight_t))

    for _ in range(iterations):
        x = update(x)
    if tolerance is not None:
        x = _iterate_to(update, x, tolerance, max_iterations - iterations)
    return x.reshape(u.shape[0], reservoir.hidden_size)


def _iterate_to(update, x: torch.Tensor, tolerance: float, steps: int) -> torch.Tensor:
    """Step each row until one step moves it by at most ``tolerance`` (max-norm), then
    hold it: a row's result does not depend on the rows solved beside it. Warns about rows
    still moving after ``steps`` more steps."""
    moving = torch.ones(x.shape[:-1], dtype=torch.bool, device=x.device).unsqueeze(-1)
    for _ in range(max(steps, 0)):
        new = update(x)
        moving = moving & ((new - x).abs().amax(-1, keepdim=True) > tolerance)
        x = torch.where(moving, new, x)
        if not bool(moving.any()):
            return x
    if bool(moving.any()):
        warnings.warn(
            f"rest_state: {int(moving.sum())} of {moving.numel()} states still move by more "
            f"than tolerance={tolerance} after {steps} more steps (the update is barely "
            "contracting: spectral radius near the decay); they are the last iterates",
            RuntimeWarning,
            stacklevel=4,
        )
    return x
