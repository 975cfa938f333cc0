r"""The fixed point of a reservoir under a constant input (its "rest state").

.. math:: x^* = (1 - a\lambda)\,x^* + \lambda \tanh\big(W_{ih}[u, b] + W_{hh} x^*\big)

found from the fixed point of the linearised update, (aI − W_hh)⁻¹ W_ih[u, b], refined by
steps of the update itself. See :meth:`torch_esn.Reservoir.rest_state`.
"""

from __future__ import annotations

import torch
from torch import nn

from . import checks


def rest_state(
    reservoir: nn.Module,
    u: torch.Tensor,
    *,
    instances: torch.Tensor | None = None,
    iterations: int = 30,
) -> torch.Tensor:
    """(B, N) fixed points of ``reservoir`` (a :class:`torch_esn.Reservoir`, which calls
    this; imported by neither) for inputs ``u`` (B, M); see :meth:`Reservoir.rest_state`."""
    if reservoir.feedback_size:
        raise ValueError("rest_state needs a reservoir without output feedback")
    iterations = checks.non_negative_int("iterations", iterations)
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
    weight_t = select(reservoir.weight_hh if live else operator.weight).mT
    if not live and operator.plain:  # every instance: x ← tanh(·)
        for _ in range(iterations):
            x = torch.baddbmm(drive, x, weight_t).tanh_()
    else:
        retention = select(reservoir.retention)[:, None, None]
        rate = select(reservoir.leak_rate)[:, None, None]
        for _ in range(iterations):
            x = retention * x + rate * torch.tanh(torch.baddbmm(drive, x, weight_t))
    return x.reshape(u.shape[0], reservoir.hidden_size)
