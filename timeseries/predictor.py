"""Closed-loop (autonomous) prediction of a time series with an ESN (thesis ch. 3.2.1, 7.2)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import torch
from torch import nn

from torch_esn import ESN, delay_embed


@dataclass
class RolloutState:
    """Where a batch of closed-loop runs stands: reservoir state h (R, N), the next input
    u (R, F), and, for delay-embedded gates, the recent inputs (R, dim, F), newest first."""

    h: torch.Tensor
    u: torch.Tensor
    recent: torch.Tensor | None = None

    def repeat(self, times: int) -> RolloutState:
        """Each of the B runs repeated ``times`` times, instance-major (B·times runs)."""
        rep = lambda t: None if t is None else t.repeat_interleave(times, 0)  # noqa: E731
        return RolloutState(rep(self.h), rep(self.u), rep(self.recent))


class ClosedLoopPredictor(nn.Module):
    """One-step-ahead ESN predictor of a series, then run autonomously.

    ``fit(series)`` drives the reservoir with the series (teacher forcing: input s(t),
    target s(t+1)), fits the readout on all but the first ``washout`` steps, and stores the
    state at the end of the run — the "equilibrium" of ch. 7.2 — with the last observed
    value as the next input. ``run`` then feeds each prediction back as the next input,
    for any number of runs from stored states at once (no Python loop over runs).

    Args:
        esn: an :class:`~torch_esn.ESN` with ``input_size == output_size == F``; its readout
            may be a :class:`~torch_esn.MixtureOfReadouts`.
        washout: leading teacher-forced steps left out of the fit.
        gate_embedding: for a mixture readout, gate on a delay embedding of the input
            series of this dimension (ch. 7.2.2 uses 13) instead of on the echo state.
        ridge: overrides the readout's λ.
    """

    def __init__(
        self,
        esn: ESN,
        *,
        washout: int = 100,
        gate_embedding: int | None = None,
        ridge: float | None = None,
    ) -> None:
        super().__init__()
        if esn.reservoir.input_size != esn.output_size:
            raise ValueError(
                f"a closed-loop predictor feeds outputs back as inputs: input_size "
                f"({esn.reservoir.input_size}) must equal output_size ({esn.output_size})"
            )
        if gate_embedding is not None and not esn.is_mixture:
            raise ValueError("gate_embedding needs a MixtureOfReadouts readout")
        self.esn, self.washout, self.ridge = esn, washout, ridge
        self.gate_embedding = gate_embedding
        self.equilibrium: RolloutState | None = None

    def _batch(self, series: torch.Tensor) -> torch.Tensor:
        series = series if series.ndim == 3 else series.unsqueeze(0)
        E = self.esn.reservoir.instances
        if series.shape[0] == 1 and E > 1:
            series = series.expand(E, -1, -1)  # every instance learns the same series
        return series

    @torch.no_grad()
    def fit(self, series: torch.Tensor) -> ClosedLoopPredictor:
        """Teacher-forced fit on ``series`` (B, T, F) or (T, F); returns ``self``."""
        series = self._batch(series).to(self.esn.reservoir.weight_hh)
        u, y = series[:, :-1], series[:, 1:]
        gate = None if self.gate_embedding is None else delay_embed(u, self.gate_embedding)
        self.esn.fit(u, y, washout=self.washout, ridge=self.ridge, gate_features=gate)
        self.equilibrium = self.teacher_force(series)
        return self

    @torch.no_grad()
    def teacher_force(self, series: torch.Tensor, h0: torch.Tensor | None = None) -> RolloutState:
        """Drive the reservoir with all but the last value of ``series`` (B, T, F); the state
        from which closed-loop prediction of what follows the series starts."""
        series = self._batch(series).to(self.esn.reservoir.weight_hh)
        _, h = self.esn.reservoir(series[:, :-1], h0)
        recent = None
        if self.gate_embedding is not None:
            d = self.gate_embedding
            recent = series[:, -d:].flip(1)
            if recent.shape[1] < d:  # shorter than the embedding: zeros, as delay_embed pads
                pad = recent.new_zeros(recent.shape[0], d - recent.shape[1], recent.shape[2])
                recent = torch.cat([recent, pad], 1)
        return RolloutState(h, series[:, -1], recent)

    @torch.no_grad()
    def run(self, state: RolloutState, steps: int) -> tuple[torch.Tensor, RolloutState]:
        """``steps`` autonomous predictions from ``state``: (R, steps, F) and the new state.

        Prediction k is the model's estimate of the value ``k + 1`` steps after ``state.u``.
        """
        esn, reservoir = self.esn, self.esn.reservoir
        weight = reservoir.recurrent_weight
        h, u, recent = state.h, state.u, state.recent
        outputs = []
        for _ in range(steps):
            h = reservoir.unchecked_step(u, h, None, weight)
            z = esn.features(u, h)
            if recent is not None:
                y = esn.readout(z, v=recent.flatten(1))
            elif esn.is_mixture:
                y = esn.readout(z, v=h)
            else:
                y = esn.readout(z)
            outputs.append(y)
            if recent is not None:
                recent = torch.cat([y.unsqueeze(1), recent[:, :-1]], 1)
            u = y
        return torch.stack(outputs, 1), replace(state, h=h, u=u, recent=recent)

    def rollout(
        self, steps: int, disturbances: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, RolloutState]:
        """Closed-loop runs from the stored equilibrium.

        Args:
            steps: predictions per run.
            disturbances: (E, R, F) added to the first closed-loop input of R runs per
                instance (ch. 7.2); one undisturbed run per instance when None.

        Returns:
            (E·R, steps, F) predictions, instance-major (run r of instance e at e·R + r).
        """
        if self.equilibrium is None:
            raise RuntimeError("call fit(series) before rollout")
        start = self.equilibrium
        if disturbances is not None:
            E, R, F = disturbances.shape
            start = start.repeat(R)
            start = replace(start, u=start.u + disturbances.reshape(E * R, F).to(start.u))
        return self.run(start, steps)
