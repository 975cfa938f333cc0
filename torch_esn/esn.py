r"""ESN: reservoir + feature map + readout, run open loop (teacher forced) and closed loop.

.. math::

    x(t) = \mathrm{reservoir}(u(t), x(t-1), \hat y(t-1)), \qquad
    z(t) = \phi(u(t), x(t), \hat y(t-1)), \qquad \hat y(t) = \mathrm{readout}(z(t), v(t))

with v(t) the gate features of a gated readout (:mod:`torch_esn.features`). One closed-loop
implementation (:meth:`ESN.run`) serves :meth:`ESN.generate` and every predictor built on it,
output feedback and gate features included.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import torch
from torch import nn

from . import checks
from .deep import DeepReservoir
from .features import DelayEmbedding, EchoStateGate, EmbellishedState, GateFunction
from .readout import Readout, ReadoutProtocol
from .reservoir import Reservoir
from .threads import threads as limit_threads


@dataclass
class ClosedLoopState:
    """Where B closed-loop runs stand.

    Attributes:
        h: (B, N) reservoir state before the next input.
        u: (B, M) the next input (the last observed value, or the last prediction).
        y_prev: (B, O) ŷ(t−1) for models that feed back or read their previous output
            (None otherwise).
        gate_memory: what the gate input remembers (e.g. the recent inputs of a
            :class:`~torch_esn.DelayEmbedding`), or None.
    """

    h: torch.Tensor
    u: torch.Tensor
    y_prev: torch.Tensor | None = None
    gate_memory: torch.Tensor | None = None

    def repeat(self, times: int) -> ClosedLoopState:
        """Each of the B runs repeated ``times`` times, instance-major (B·times runs)."""
        rep = lambda t: None if t is None else t.repeat_interleave(times, 0)  # noqa: E731
        return ClosedLoopState(rep(self.h), rep(self.u), rep(self.y_prev), rep(self.gate_memory))


GateInput = EchoStateGate | DelayEmbedding | GateFunction


class ESN(nn.Module):
    r"""An echo state network: :class:`Reservoir`, feature map φ and readout.

    Shapes: ``u`` (B, T, M) or unbatched (T, M); targets and predictions (B, T, O);
    states (B, N). With ``reservoir.instances = E`` the readout holds E instances as well.

    Args:
        reservoir: the :class:`Reservoir` (its ``feedback_size`` must be 0 or O).
        output_size: O.
        features: the feature map φ, default :class:`EmbellishedState` ``[u, x]``.
        readout: any readout of the protocol :class:`~torch_esn.readout.ReadoutProtocol`
            taking F = ``features.num_features(M, N, O)`` inputs with E instances; default a
            :class:`Readout`.
        ridge: λ for the default readout.
        gate_input: for a gated readout (a mixture of readouts), where its gate features
            v(t) come from: :class:`~torch_esn.EchoStateGate` (the echo state, default),
            :class:`~torch_esn.DelayEmbedding` or :class:`~torch_esn.GateFunction`. The same
            source serves fitting, open loop and closed loop.
    """

    def __init__(
        self,
        reservoir: Reservoir,
        output_size: int,
        *,
        features: nn.Module | None = None,
        readout: ReadoutProtocol | None = None,
        ridge: float = 0.0,
        gate_input: GateInput | None = None,
    ) -> None:
        super().__init__()
        if not isinstance(reservoir, (Reservoir, DeepReservoir)):
            raise TypeError(
                f"reservoir must be a Reservoir or DeepReservoir, got {type(reservoir).__name__}"
            )
        self.output_size = checks.positive_int("output_size", output_size)
        O = self.output_size  # noqa: E741 - the thesis's name for the output size
        if reservoir.feedback_size not in (0, O):
            raise ValueError(
                f"reservoir.feedback_size must be 0 or output_size={O}, "
                f"got {reservoir.feedback_size}"
            )
        self.reservoir = reservoir
        self.features = EmbellishedState() if features is None else features
        M, N, E = reservoir.input_size, reservoir.hidden_size, reservoir.instances
        F = self.features.num_features(M, N, O)
        if readout is None:
            readout = Readout(
                F, O, instances=E, ridge=ridge, device=reservoir.device, dtype=reservoir.dtype
            )
        if not isinstance(readout, ReadoutProtocol):
            raise TypeError(
                "readout must implement the readout protocol (forward(z, v=None), "
                f"fit(z, y, *, v=None, ...), gated, ...), got {type(readout).__name__}"
            )
        for name, have, want in (
            ("in_features", readout.in_features, F),
            ("out_features", readout.out_features, O),
            ("instances", readout.instances, E),
        ):
            if have != want:
                raise ValueError(
                    f"readout.{name} is {have}, but this ESN needs {want} (features "
                    f"{type(self.features).__name__} of M={M}, N={N}, O={O}; {E} reservoir "
                    "instance(s))"
                )
        self.readout = readout
        self.gate_input = EchoStateGate() if gate_input is None else gate_input

    @property
    def uses_previous_output(self) -> bool:
        """Whether ŷ(t−1) enters the reservoir (feedback) or the features."""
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

    def _gate_features(self, u, x, given):
        if not self.readout.gated:
            if given is not None:
                raise ValueError("gate_features are only read by a gated readout")
            return None
        if given is not None:
            return given
        self._check_gate_input()
        return self.gate_input.sequence(u, x)

    def _check_gate_input(self) -> None:
        D = self.gate_input.num_features(self.reservoir.input_size, self.reservoir.hidden_size)
        if self.readout.gate.in_features != D:
            raise ValueError(
                f"the readout's gate takes {self.readout.gate.in_features} features, but the "
                f"gate input {type(self.gate_input).__name__} gives {D}: pass gate_features, "
                "or build the ESN with a matching gate_input"
            )

    def forward(
        self,
        u: torch.Tensor,
        h0: torch.Tensor | None = None,
        y_prev: torch.Tensor | None = None,
        gate_features: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Open-loop prediction: u (B, T, M) → (ŷ (B, T, O), h_T (B, N)).

        ``y_prev`` (B, T, O) supplies ŷ(t−1) (teacher values) when the model uses it;
        ``gate_features`` (B, T, D) replace the gate input's features for a gated readout.
        """
        u, unbatched = _batched(u)
        y_prev = None if y_prev is None else _batched(y_prev)[0]
        gate_features = None if gate_features is None else _batched(gate_features)[0]
        z, x, h = self.states(u, h0, y_prev)
        y = self.readout(z, self._gate_features(u, x, gate_features))
        return (y[0], h[0]) if unbatched else (y, h)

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
            gate_features: (B, T, D) gate features of a gated readout (default: from
                ``gate_input``).

        When the model uses ŷ(t−1), the teacher value y(t−1) stands in for it (zero at
        t = 0).
        """
        u, _ = _batched(u)
        y, _ = _batched(y)
        checks.tensor("y", y, ndim=3, last=self.output_size)
        if y.shape[:2] != u.shape[:2]:
            raise ValueError(
                f"y must have shape (B, T) = {tuple(u.shape[:2])} in front, got {tuple(y.shape)}"
            )
        checks.non_negative_int("washout", washout)
        if washout >= u.shape[1]:
            raise ValueError(f"washout must be smaller than T = {u.shape[1]}, got {washout}")
        y_prev = _teacher_previous(y) if self.uses_previous_output else None
        with torch.no_grad():
            z, x, _ = self.states(u, h0, y_prev)
            v = self._gate_features(
                u, x, None if gate_features is None else _batched(gate_features)[0]
            )
        if sample_weight is not None:
            sample_weight = _batched(sample_weight, rank=1)[0][:, washout:]
        self.readout.fit(
            z[:, washout:],
            y[:, washout:],
            v=None if v is None else v[:, washout:],
            ridge=ridge,
            sample_weight=sample_weight,
        )
        return self

    # ------------------------------------------------------------------ closed loop
    def _check_closed_loop(self) -> None:
        if self.reservoir.input_size != self.output_size:
            raise ValueError(
                f"a closed loop feeds predictions back as inputs, so input_size "
                f"({self.reservoir.input_size}) must equal output_size ({self.output_size})"
            )

    @torch.no_grad()
    def warm_up(self, series: torch.Tensor, h0: torch.Tensor | None = None) -> ClosedLoopState:
        """Teacher-force a one-step-ahead predictor through ``series`` (B, T, M): inputs
        s(1..T−1), previous outputs the teacher values (as :meth:`fit` on
        ``(series[:, :-1], series[:, 1:])`` sees them), and return the state from which the
        closed loop continues the series, its next input s(T)."""
        self._check_closed_loop()
        series, _ = _batched(series)
        series = checks.tensor("series", series, ndim=3, last=self.output_size)
        u = series[:, :-1]
        feedback = _teacher_previous(series[:, 1:]) if self.reservoir.feedback_size else None
        h = self.reservoir.last_state(u, h0, feedback)
        last = series[:, -1]
        return ClosedLoopState(
            h,
            last,
            last if self.uses_previous_output else None,
            self.gate_input.start(u, len(series)) if self.readout.gated else None,
        )

    def run(
        self,
        state: ClosedLoopState,
        steps: int,
        *,
        grad: bool = False,
        threads: int | None = 1,
        targets: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, ClosedLoopState]:
        """``steps`` closed-loop predictions from ``state``, each fed back as the next input
        (and as ŷ(t−1) where the model uses it): (B, steps, O) and the new state.

        Prediction k estimates the value ``k + 1`` steps after ``state.u``. The rollout keeps
        no autograd graph unless ``grad=True`` (backpropagation through the loop). The loop
        runs on ``threads`` torch threads (default 1, robust on a busy machine:
        :mod:`torch_esn.threads`; None keeps torch's count).

        **FORCE learning** (Sussillo & Abbott 2009): with ``targets`` (B, steps, O) and an
        online readout (:class:`~torch_esn.RLSReadout`), every step updates the readout
        towards the target while the loop keeps running on its own (a-priori) predictions,
        which are what is fed back and returned."""
        self._check_closed_loop()
        checks.positive_int("steps", steps)
        reservoir = self.reservoir
        like = reservoir.recurrent_basis
        h = checks.tensor("state.h", state.h, ndim=2, last=reservoir.hidden_size, like=like)
        u = checks.tensor("state.u", state.u, ndim=2, last=self.output_size, like=like)
        if h.shape[0] != u.shape[0]:
            raise ValueError(f"state.h has batch size {h.shape[0]} but state.u has {u.shape[0]}")
        checks.batch_for_instances("state.u", u.shape[0], reservoir.instances)
        y_prev = state.y_prev
        if self.uses_previous_output:
            if y_prev is None:
                raise ValueError(
                    "state.y_prev is required: the model feeds back or reads its previous "
                    "output ŷ(t−1), and a closed loop without it would drop that term"
                )
            y_prev = checks.tensor("state.y_prev", y_prev, ndim=2, last=self.output_size, like=like)
            if y_prev.shape[0] != u.shape[0]:
                raise ValueError(
                    f"state.y_prev has batch size {y_prev.shape[0]} but state.u has {u.shape[0]}"
                )
        if self.readout.gated:
            self._check_gate_input()
        if targets is not None:
            if not callable(getattr(self.readout, "update", None)):
                raise TypeError(
                    f"learning from targets in closed loop needs an online readout with "
                    f"update(z, y) (RLSReadout, LMSReadout), got {type(self.readout).__name__}"
                )
            targets = checks.tensor("targets", targets, ndim=3, last=self.output_size, like=like)
            if targets.shape[:2] != (u.shape[0], steps):
                raise ValueError(
                    f"targets must have shape ({u.shape[0]}, {steps}, {self.output_size}), "
                    f"got {tuple(targets.shape)}"
                )
        with torch.set_grad_enabled(grad and torch.is_grad_enabled()), limit_threads(threads):
            return self._loop(h, u, y_prev, state.gate_memory, steps, targets)

    def _loop(self, h, u, y_prev, memory, steps, targets=None):
        reservoir, gated = self.reservoir, self.readout.gated
        feedback = reservoir.feedback_size > 0
        outputs = []
        for _ in range(steps):
            h = reservoir.step(u, h, y_prev if feedback else None, check=False)
            z = self.features(u, h, y_prev)
            if gated:
                v, memory = self.gate_input.step(u, h, memory)
                y = self.readout(z, v)
            else:
                y = self.readout(z)
            if targets is not None:  # FORCE: learn from the target, run on the prediction
                self.readout.update(z, targets[:, len(outputs)])
            outputs.append(y)
            u = y
            y_prev = y if y_prev is not None else None
        predictions = torch.stack(outputs, dim=1)
        return predictions, ClosedLoopState(h, u, y_prev, memory)

    def generate(
        self,
        steps: int,
        u0: torch.Tensor,
        h0: torch.Tensor,
        y_prev: torch.Tensor | None = None,
        *,
        grad: bool = False,
        threads: int | None = 1,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Closed-loop run from a state: each prediction is the next input (M = O).

        Args:
            steps: number of predictions.
            u0: (B, M) first input, e.g. the last observed value or the last prediction.
            h0: (B, N) state before that input, e.g. ``h_T`` of a teacher-forced run.
            y_prev: (B, O) ŷ(t−1) for the first step when the model uses it (default u0).
            grad: keep the autograd graph of the rollout (default: none is kept).
            threads: torch threads for the loop (see :meth:`run`).

        Returns:
            ``(ŷ, h)``: (B, steps, O) predictions and the final state. A gated readout's
            gate input starts with no memory (a delay embedding sees zeros before u0); use
            :meth:`warm_up` and :meth:`run` to continue a series instead.
        """
        if self.uses_previous_output and y_prev is None:
            y_prev = u0
        state = replace(
            ClosedLoopState(h0, u0), y_prev=y_prev if self.uses_previous_output else None
        )
        predictions, end = self.run(state, steps, grad=grad, threads=threads)
        return predictions, end.h


def _teacher_previous(y: torch.Tensor) -> torch.Tensor:
    """ŷ(t−1) in teacher forcing: the targets shifted by one step, zero at t = 0."""
    return torch.cat([torch.zeros_like(y[:, :1]), y[:, :-1]], 1)


def _batched(t: torch.Tensor, rank: int = 2) -> tuple[torch.Tensor, bool]:
    """Add a batch dimension to an unbatched (T, F) tensor (or (T,) for rank 1)."""
    if isinstance(t, torch.Tensor) and t.ndim == rank:
        return t.unsqueeze(0), True
    return t, False
