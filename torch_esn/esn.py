"""ESN: reservoir + embellished state + readout, open loop and closed loop."""

from __future__ import annotations

import torch
from torch import nn

from . import _checks
from .features import EmbellishedState
from .readout import Readout
from .reservoir import Reservoir


class ESN(nn.Module):
    r"""An echo state network: :class:`Reservoir`, feature map and readout.

    .. math::

        x(t) = \mathrm{reservoir}(u(t), x(t-1), \hat y(t-1)), \qquad
        z(t) = \phi(u(t), x(t), \hat y(t-1)), \qquad \hat y(t) = W_{out} z(t)

    Shapes: ``u`` (B, T, M) or unbatched (T, M); targets and predictions (B, T, O);
    states (B, N). With ``reservoir.instances = E`` the readout holds E instances as well.

    Args:
        reservoir: the :class:`Reservoir` (its ``feedback_size`` must be 0 or O).
        output_size: O.
        features: the feature map φ, default :class:`EmbellishedState` ``[u, x]``.
        readout: a readout taking F = ``features.num_features(M, N, O)`` inputs; default a
            :class:`Readout` with ``instances = reservoir.instances``. A
            :class:`~torch_esn.mixture.MixtureOfReadouts` is gated on the echo state x(t)
            unless ``fit``/``forward`` are given other gate features.
        ridge: λ for the default readout.
    """

    def __init__(
        self,
        reservoir: Reservoir,
        output_size: int,
        *,
        features: nn.Module | None = None,
        readout: nn.Module | None = None,
        ridge: float = 0.0,
    ) -> None:
        super().__init__()
        self.output_size = _checks.positive_int("output_size", output_size)
        if reservoir.feedback_size not in (0, output_size):
            raise ValueError(
                f"reservoir.feedback_size must be 0 or output_size={output_size}, "
                f"got {reservoir.feedback_size}"
            )
        self.reservoir = reservoir
        self.features = EmbellishedState() if features is None else features
        if readout is None:
            readout = Readout(
                self.features.num_features(
                    reservoir.input_size, reservoir.hidden_size, output_size
                ),
                output_size,
                instances=reservoir.instances,
                ridge=ridge,
                device=reservoir.weight_hh.device,
                dtype=reservoir.weight_hh.dtype,
            )
        self.readout = readout

    @property
    def uses_previous_output(self) -> bool:
        return self.reservoir.feedback_size > 0 or getattr(self.features, "previous_output", False)

    def states(
        self, u: torch.Tensor, h0: torch.Tensor | None = None, y_prev: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Teacher-forced run: (features z (B, T, F), states x (B, T, N), last state h_T)."""
        if self.uses_previous_output and y_prev is None:
            raise ValueError(
                "y_prev (B, T, O), the previous output at each step, is required: the model "
                "feeds back or reads its previous output"
            )
        feedback = y_prev if self.reservoir.feedback_size else None
        x, h = self.reservoir(u, h0, feedback)
        return self.features(u, x, y_prev), x, h

    def forward(
        self,
        u: torch.Tensor,
        h0: torch.Tensor | None = None,
        y_prev: torch.Tensor | None = None,
        gate_features: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Open-loop prediction: u (B, T, M) → (ŷ (B, T, O), h_T (B, N)).

        ``y_prev`` (B, T, O) supplies ŷ(t−1) (teacher values) when the model uses it;
        ``gate_features`` (B, T, D) replace the echo state as a mixture's gate input.
        """
        u, unbatched = _batched(u)
        y_prev = None if y_prev is None else _batched(y_prev)[0]
        z, x, h = self.states(u, h0, y_prev)
        y = self._read(z, x, gate_features)
        return (y[0], h[0]) if unbatched else (y, h)

    @property
    def is_mixture(self) -> bool:
        return getattr(self.readout, "needs_gate_input", False)

    def _read(self, z, x, gate_features=None):
        if not self.is_mixture:
            if gate_features is not None:
                raise ValueError("gate_features are only used by a MixtureOfReadouts readout")
            return self.readout(z)
        if gate_features is not None and gate_features.ndim == z.ndim - 1:
            gate_features = gate_features.unsqueeze(0)
        return self.readout(z, v=x if gate_features is None else gate_features)

    def fit(
        self,
        u: torch.Tensor,
        y: torch.Tensor,
        *,
        washout: int = 0,
        h0: torch.Tensor | None = None,
        ridge: float | None = None,
        sample_weight: torch.Tensor | None = None,
        gate_features: torch.Tensor | None = None,
    ) -> ESN:
        """Teacher-forced fit of the readout on (u, y); returns ``self``.

        Args:
            u: (B, T, M) or (T, M) inputs; y: matching (B, T, O) or (T, O) targets.
            washout: leading steps left out of the fit (the transient from ``h0``).
            ridge: λ, overriding the readout's default.
            sample_weight: (B, T) or (T,) row weights.
            gate_features: (B, T, D) gate input of a mixture readout (default: the states).

        When the model uses ŷ(t−1), the teacher value y(t−1) stands in for it (zero at
        t = 0).
        """
        u, _ = _batched(u)
        y, _ = _batched(y)
        _checks.tensor("y", y, ndim=3, last=self.output_size)
        if y.shape[:2] != u.shape[:2]:
            raise ValueError(
                f"y must have shape (B, T) = {tuple(u.shape[:2])} in front, got {tuple(y.shape)}"
            )
        _checks.non_negative_int("washout", washout)
        if washout >= u.shape[1]:
            raise ValueError(f"washout must be smaller than T = {u.shape[1]}, got {washout}")
        y_prev = (
            torch.cat([torch.zeros_like(y[:, :1]), y[:, :-1]], 1)
            if self.uses_previous_output
            else None
        )
        with torch.no_grad():
            z, x, _ = self.states(u, h0, y_prev)
        if sample_weight is not None:
            sample_weight = _batched(sample_weight, rank=1)[0][:, washout:]
        kwargs = dict(ridge=ridge, sample_weight=sample_weight)
        if self.is_mixture:
            v = x if gate_features is None else _batched(gate_features)[0]
            kwargs["v"] = v[:, washout:]
        elif gate_features is not None:
            raise ValueError("gate_features are only used by a MixtureOfReadouts readout")
        self.readout.fit(z[:, washout:], y[:, washout:], **kwargs)
        return self

    def generate(
        self,
        steps: int,
        u0: torch.Tensor,
        h0: torch.Tensor,
        y_prev: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Closed-loop run: each prediction is the next input (requires M = O). A mixture
        readout is gated on the echo state.

        Args:
            steps: number of predictions.
            u0: (B, M) first input, e.g. the last observed value or the last prediction.
            h0: (B, N) state before that input, e.g. ``h_T`` of a teacher-forced run.
            y_prev: (B, O) ŷ(t−1) for the first step when the model uses it (default u0).

        Returns:
            ``(ŷ, h)``: (B, steps, O) predictions and the final state.
        """
        _checks.positive_int("steps", steps)
        if self.reservoir.input_size != self.output_size:
            raise ValueError(
                f"generate feeds predictions back as inputs, so input_size "
                f"({self.reservoir.input_size}) must equal output_size ({self.output_size})"
            )
        reservoir = self.reservoir
        u = _checks.tensor("u0", u0, ndim=2, last=self.output_size, like=reservoir.weight_hh)
        h = _checks.tensor("h0", h0, ndim=2, last=reservoir.hidden_size, like=reservoir.weight_hh)
        if h.shape[0] != u.shape[0]:
            raise ValueError(f"h0 has batch size {h.shape[0]} but u0 has {u.shape[0]}")
        _checks.batch_for_instances("u0", u.shape[0], reservoir.instances)
        if y_prev is not None:
            y_prev = _checks.tensor("y_prev", y_prev, ndim=2, last=self.output_size, like=u)
        y_prev = u if y_prev is None else y_prev
        feedback = reservoir.feedback_size > 0
        weight = reservoir.recurrent_weight
        outputs = []
        for _ in range(steps):
            h = reservoir.unchecked_step(u, h, y_prev if feedback else None, weight)
            y = self._read(self.features(u, h, y_prev), h)
            outputs.append(y)
            u = y_prev = y
        return torch.stack(outputs, dim=1), h


def _batched(t: torch.Tensor, rank: int = 2) -> tuple[torch.Tensor, bool]:
    """Add a batch dimension to an unbatched (T, F) tensor (or (T,) for rank 1)."""
    if isinstance(t, torch.Tensor) and t.ndim == rank:
        return t.unsqueeze(0), True
    return t, False
