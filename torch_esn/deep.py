r"""A deep echo state network's reservoir (Gallicchio & Micheli 2017): a stack of
reservoirs, each driven by the states of the one below at the same step,

.. math::

    x^{(1)}(t) = f_1\big(x^{(1)}(t-1), u(t)\big), \qquad
    x^{(l)}(t) = f_l\big(x^{(l)}(t-1), x^{(l-1)}(t)\big) \quad (l > 1),

with :math:`f_l` the update of layer l (a :class:`~torch_esn.Reservoir` with its own
hyperparameters). Its state is every layer's, concatenated:
:math:`x = [x^{(1)}, …, x^{(L)}]`, (B, ΣN_l), so the readouts, the mixture and the closed
loop of :class:`~torch_esn.ESN` read all layers (a feature map can pick some).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from . import checks
from .reservoir import Reservoir


class DeepReservoir(nn.Module):
    """A stack of reservoirs, layer l driven by layer l − 1's states (module docstring).

    Args:
        layers: the reservoirs, bottom first: layer 0 takes the input, layer l > 0 has
            ``input_size`` equal to layer l − 1's ``hidden_size``; all with the same
            instances, dtype and device, none with output feedback.

    Shapes as :class:`~torch_esn.Reservoir`'s, with ``hidden_size`` = ΣN_l.

    Example::

        deep = DeepReservoir([Reservoir(1, 100, leak_rate=0.5, seed=0),
                              Reservoir(100, 100, leak_rate=0.2, input_scale=0.5, seed=1)])
        esn = ESN(deep, 1, ridge=1e-6)  # reads both layers' states
    """

    feedback_size = 0

    def __init__(self, layers: Sequence[Reservoir]) -> None:
        super().__init__()
        layers = list(layers)
        if not layers or not all(isinstance(r, Reservoir) for r in layers):
            raise TypeError("layers must be a non-empty sequence of torch_esn.Reservoir")
        first = layers[0]
        for l, layer in enumerate(layers):  # noqa: E741 - the layer index of the equations
            if layer.feedback_size:
                raise ValueError(f"layer {l} has output feedback; a deep reservoir has none")
            if (layer.instances, layer.dtype, layer.device) != (
                first.instances,
                first.dtype,
                first.device,
            ):
                raise ValueError(
                    f"layer {l} has instances/dtype/device {layer.instances}/{layer.dtype}/"
                    f"{layer.device}, layer 0 {first.instances}/{first.dtype}/{first.device}"
                )
            if l and layer.input_size != layers[l - 1].hidden_size:
                raise ValueError(
                    f"layer {l} takes {layer.input_size} inputs but layer {l - 1} has "
                    f"{layers[l - 1].hidden_size} units"
                )
        self.layers = nn.ModuleList(layers)
        self.sizes = [layer.hidden_size for layer in layers]
        self.input_size = first.input_size
        self.hidden_size = sum(self.sizes)
        self.instances = first.instances

    @property
    def dtype(self) -> torch.dtype:
        return self.layers[0].dtype

    @property
    def device(self) -> torch.device:
        return self.layers[0].device

    @property
    def recurrent_basis(self) -> torch.Tensor:
        """Layer 0's (for the dtype and device of states)."""
        return self.layers[0].recurrent_basis

    def layer_states(self, x: torch.Tensor) -> list[torch.Tensor]:
        """Each layer's part of states x (…, ΣN_l), bottom first."""
        return list(x.split(self.sizes, -1))

    def initial_state(self, batch_size: int | None = None) -> torch.Tensor:
        """The zero state (B, ΣN_l)."""
        batch = self.instances if batch_size is None else batch_size
        checks.batch_for_instances("batch_size", batch, self.instances)
        return self.recurrent_basis.new_zeros(batch, self.hidden_size)

    def _starts(self, h0: torch.Tensor | None, batch: int) -> list[torch.Tensor | None]:
        if h0 is None:
            return [None] * len(self.layers)
        h0 = checks.tensor("h0", h0, ndim=2, last=self.hidden_size, like=self.recurrent_basis)
        if h0.shape[0] != batch:
            raise ValueError(f"h0 has batch size {h0.shape[0]} but u has {batch}")
        return self.layer_states(h0)

    def forward(
        self, u: torch.Tensor, h0: torch.Tensor | None = None, feedback: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """All layers over the sequence u (B, T, M): ``(states (B, T, ΣN_l), h_T (B, ΣN_l))``
        — each layer in one call of its own (the fused kernel where it runs)."""
        if feedback is not None:
            raise ValueError("a deep reservoir takes no output feedback")
        states, lasts = [], []
        inputs = u
        for layer, start in zip(self.layers, self._starts(h0, u.shape[0]), strict=True):
            inputs, last = layer(inputs, start)
            states.append(inputs)
            lasts.append(last)
        return torch.cat(states, -1), torch.cat(lasts, -1)

    def last_state(
        self, u: torch.Tensor, h0: torch.Tensor | None = None, feedback: torch.Tensor | None = None
    ) -> torch.Tensor:
        """The state after the sequence u, (B, ΣN_l)."""
        return self(u, h0, feedback)[1]

    def step(
        self,
        u: torch.Tensor,
        h: torch.Tensor,
        feedback: torch.Tensor | None = None,
        *,
        check: bool = True,
    ) -> torch.Tensor:
        """One step of every layer, bottom up: u (B, M), h (B, ΣN_l) → (B, ΣN_l)."""
        if feedback is not None:
            raise ValueError("a deep reservoir takes no output feedback")
        if check:
            h = checks.tensor("h", h, ndim=2, last=self.hidden_size, like=self.recurrent_basis)
        new, inputs = [], u
        for layer, part in zip(self.layers, self.layer_states(h), strict=True):
            inputs = layer.step(inputs, part, check=check)
            new.append(inputs)
        return torch.cat(new, -1)
