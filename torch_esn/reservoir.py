"""The echo-state reservoir module: its weights and coefficients, and the leaky update."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import torch
from torch import nn

from . import checks
from .coefficients import LEARNABLE
from .operator import StepOperator, build_operator
from .rest import rest_state as _rest_state
from .weights import DISTRIBUTIONS, draw_bases


class Reservoir(nn.Module):
    r"""Leaky-integrator echo-state reservoir (thesis eq. 3.9, 5.1–5.2).

    .. math::

        x(t) = (1 - a\lambda)\,x(t-1)
               + \lambda \tanh\big(W_{ih}\,[u(t), b] + W_{hh}\,x(t-1) + W_{fb}\,\hat y(t-1)\big)

    with :math:`W_{hh} = \alpha\,W_0 / |\lambda_{max}(W_0)|` for a sparse random :math:`W_0`
    of density ρ (:attr:`recurrent_basis` is the unit-radius :math:`W_0/|\lambda_{max}|`) and
    :math:`W_{ih} = \sigma_{in} V` for a sparse random :math:`V` with entries in [−1, 1]
    (:attr:`input_basis`). The update has two coefficients, the leak rate λ and the retention
    r = 1 − aλ of the previous state, given in one of two equivalent forms:

    * ``leak_rate=λ`` (and ``decay=1``): the common leaky ESN ``x ← (1−λ)x + λ tanh(·)``;
      ``leak_rate=1`` is the plain ESN of eq. 3.9;
    * the thesis's ``time_constant=C``, ``decay=a``, ``dt=Δt``: λ = Δt / C, giving
      ``x ← (1 − aΔt/C) x + (Δt/C) tanh(·)`` (eq. 5.1–5.2).

    Shapes: inputs ``u`` are (B, T, input_size), one step (B, input_size); the state is
    (B, hidden_size); feedback ŷ(t−1) is (B, T, feedback_size) or (B, feedback_size).

    **Instances.** ``instances=E`` holds E independent random reservoirs (their own weights
    and coefficients) stepped as one tensor program. A batch of B = k·E elements is laid out
    instance-major: element b uses instance b // k (so with B = E, element b uses instance
    b, and k > 1 runs k sequences per reservoir). With E = 1 any batch size shares the one
    reservoir. Instance e is drawn from seed ``seed + e`` (or ``seed[e]``), so it equals a
    single reservoir built with that seed.

    Args:
        input_size: M, size of u(t) (without the bias input).
        hidden_size: N, number of reservoir units.
        spectral_radius: α ≥ 0, the spectral radius after scaling (scalar or per instance).
        density: ρ, fraction of nonzero recurrent weights, in (0, 1].
        distribution: recurrent nonzeros from ``"binary"`` {−1, +1} (thesis), ``"uniform"``
            U[−1, 1] or ``"normal"``.
        input_scale: σ_in ≥ 0; input weights are U[−σ_in, σ_in] (scalar or per instance).
        input_density: fraction of nonzero input weights, in (0, 1].
        input_bias: b, a constant input appended to u(t) with its own input weights
            (0.2 in the thesis's control problems, ch. 5–6; scalar or per instance);
            ``None`` for none.
        feedback_size: size of the fed-back output ŷ(t−1); 0 for no feedback.
        feedback_scale, feedback_density: scale and density of W_fb (uniform entries).
        leak_rate: λ in (0, 1] (scalar or per instance). Exclusive with ``time_constant``.
        time_constant, dt: the thesis's C and Δt; λ = dt / time_constant.
        decay: a > 0, multiplying λ in the retention 1 − aλ, which must lie in [0, 1).
        instances: E, number of independent reservoirs.
        learnable: names among ``"spectral_radius"``, ``"leak_rate"``, ``"input_scale"`` to
            hold as ``nn.Parameter`` (gradients flow through time); others are buffers.
        seed: int (instance e uses ``seed + e``) or one int per instance.
        generator: a ``torch.Generator`` to draw all instances from, instead of ``seed``.
        device, dtype: where and in what precision the weights live (default float32).
            Weights are drawn in float64 on the CPU and then cast, so a seed gives the same
            reservoir on every device.
    """

    def __init__(
        self,
        input_size: int,
        hidden_size: int,
        *,
        spectral_radius: float | Sequence[float] = 0.9,
        density: float = 0.1,
        distribution: str = "uniform",
        input_scale: float | Sequence[float] = 1.0,
        input_density: float = 1.0,
        input_bias: float | Sequence[float] | None = None,
        feedback_size: int = 0,
        feedback_scale: float = 1.0,
        feedback_density: float = 1.0,
        leak_rate: float | Sequence[float] | None = None,
        time_constant: float | None = None,
        dt: float | None = None,
        decay: float | Sequence[float] = 1.0,
        instances: int = 1,
        learnable: Iterable[str] = (),
        seed: int | Sequence[int] | None = None,
        generator: torch.Generator | None = None,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__()
        self.input_size = checks.positive_int("input_size", input_size)
        self.hidden_size = checks.positive_int("hidden_size", hidden_size)
        self.instances = E = checks.positive_int("instances", instances)
        self.feedback_size = checks.non_negative_int("feedback_size", feedback_size)
        self.density = checks.density("density", density)
        self.input_density = checks.density("input_density", input_density)
        self.feedback_density = checks.density("feedback_density", feedback_density)
        self.distribution = checks.choice("distribution", distribution, DISTRIBUTIONS)
        feedback_scale = checks.finite_number("feedback_scale", feedback_scale)
        dtype = checks.floating_dtype("dtype", dtype or torch.get_default_dtype())
        device = checks.device("device", device)
        learnable = tuple(learnable)
        for name in learnable:
            checks.choice("learnable", name, LEARNABLE)

        rate = checks.per_instance("leak_rate", checks.leak_rate(leak_rate, time_constant, dt), E)
        decay = checks.per_instance("decay", decay, E)
        checks.leaky_coefficients(rate, decay)
        coefficients = {
            "spectral_radius": checks.per_instance(
                "spectral_radius", spectral_radius, E, minimum=0.0
            ),
            "leak_rate": rate,
            "input_scale": checks.per_instance("input_scale", input_scale, E, minimum=0.0),
        }
        for name, value in coefficients.items():
            if name in learnable:
                self.register_parameter(name, nn.Parameter(value))
            else:
                self.register_buffer(name, value)
        self.register_buffer("decay", decay)
        bias = None if input_bias is None else checks.per_instance("input_bias", input_bias, E)
        self.register_buffer("input_bias", bias)

        bases = draw_bases(
            hidden_size,
            self.input_size + (bias is not None),
            instances=E,
            density=self.density,
            distribution=distribution,
            input_density=self.input_density,
            feedback_size=self.feedback_size,
            feedback_scale=feedback_scale,
            feedback_density=self.feedback_density,
            seed=seed,
            generator=generator,
        )
        self.register_buffer("recurrent_basis", bases.recurrent)  # (E, N, N), unit radius
        self.register_buffer("input_basis", bases.input)  # (E, N, M'), entries in [−1, 1]
        self.register_buffer("weight_fb", bases.feedback)  # (E, N, O), applied as is
        self._cache: tuple[tuple, StepOperator] | None = None
        self.to(device=device, dtype=dtype)

    # ------------------------------------------------------------------ weights
    @property
    def weight_hh(self) -> torch.Tensor:
        """The applied recurrent weights W_hh = α W₀ / |λ_max(W₀)|, (E, N, N)."""
        return self.spectral_radius[:, None, None] * self.recurrent_basis

    @property
    def weight_ih(self) -> torch.Tensor:
        """The applied input weights W_ih = σ_in V, (E, N, M) or (E, N, M + 1) with the bias
        column last."""
        return self.input_scale[:, None, None] * self.input_basis

    @property
    def retention(self) -> torch.Tensor:
        """r = 1 − aλ, the coefficient of x(t−1), (E,)."""
        return 1.0 - self.decay * self.leak_rate

    @property
    def dtype(self) -> torch.dtype:
        return self.recurrent_basis.dtype

    @property
    def device(self) -> torch.device:
        return self.recurrent_basis.device

    def operator(self, *, live: bool | None = None) -> StepOperator:
        """The update's tensors (:class:`~torch_esn.operator.StepOperator`).

        Outside autograd (or when nothing requires a gradient) it is built once per version
        of the weights and coefficients and cached: an in-place edit bumps a tensor's
        version counter and so rebuilds it. An edit through ``.data`` or ``.numpy()``
        bypasses the version counters (PyTorch gives ``.data`` a counter of its own): call
        :meth:`refresh` after one, or edit in place under ``torch.no_grad()``.
        ``live=True`` (the default when a coefficient requires a gradient and grad mode is
        on) builds it from the live tensors instead."""
        if live is None:
            live = self._needs_grad()
        if live:
            return self._build_operator(live=True)
        key = tuple(
            (t.data_ptr(), t._version, t.dtype, t.device)
            for t in (*self.parameters(), *self.buffers())
        )
        if self._cache is None or self._cache[0] != key:
            self._cache = key, self._build_operator(live=False)
        return self._cache[1]

    def refresh(self) -> None:
        """Forget the cached update (:meth:`operator`): the next call builds it from the
        current weights and coefficients, e.g. after ``r.spectral_radius.data.fill_(0.3)``."""
        self._cache = None

    def _build_operator(self, live: bool) -> StepOperator:
        return build_operator(
            self.weight_hh,
            self.weight_ih,
            self.input_size,
            self.input_bias,
            self.weight_fb,
            self.decay,
            self.leak_rate,
            live=live,
        )

    def _needs_grad(self, *tensors: torch.Tensor | None) -> bool:
        return torch.is_grad_enabled() and (
            any(p.requires_grad for p in self.parameters())
            or any(t is not None and t.requires_grad for t in tensors)
        )

    # ------------------------------------------------------------------ state
    def initial_state(self, batch_size: int | None = None) -> torch.Tensor:
        """The zero state (thesis ch. 5.1.5), shape (B, N); B defaults to ``instances``."""
        batch = self.instances if batch_size is None else batch_size
        checks.batch_for_instances("batch_size", batch, self.instances)
        return self.recurrent_basis.new_zeros(batch, self.hidden_size)

    def reset(self, h: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """Return ``h`` with the rows selected by the boolean ``mask`` (B,) set to zero."""
        h = checks.tensor("h", h, ndim=2, last=self.hidden_size, like=self.recurrent_basis)
        if mask is None:
            return torch.zeros_like(h)
        mask = checks.mask("mask", mask, h.shape[0])
        return h.masked_fill(mask.to(h.device).unsqueeze(-1), 0.0)

    # ------------------------------------------------------------------ update
    def step(
        self,
        u: torch.Tensor,
        h: torch.Tensor,
        feedback: torch.Tensor | None = None,
        *,
        check: bool = True,
    ) -> torch.Tensor:
        """One update: u (B, M), h (B, N), feedback (B, feedback_size) → new state (B, N).

        ``check=False`` skips the argument checks, for loops that checked their inputs once
        (a diverging closed loop then yields inf/NaN rather than an error)."""
        if check:
            u = checks.tensor("u", u, ndim=2, last=self.input_size, like=self.recurrent_basis)
            h = checks.state("h", h, u.shape[0], self.hidden_size, self.recurrent_basis)
            checks.batch_for_instances("u", u.shape[0], self.instances)
            feedback = checks.feedback(
                feedback, u.shape[:-1], self.feedback_size, self.recurrent_basis
            )
        E = self.instances
        operator = self.operator(live=self._needs_grad(u, h, feedback))
        fb = None if feedback is None else feedback.reshape(E, -1, self.feedback_size)
        new = operator.step(u.reshape(E, -1, u.shape[-1]), h.reshape(E, -1, self.hidden_size), fb)
        return new.reshape(h.shape)

    def candidate_steps(
        self,
        u: torch.Tensor,
        h: torch.Tensor,
        *,
        out: torch.Tensor | None = None,
        squares: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Next states for C candidate inputs from one state each (no argument checks).

        ``u`` (B, C, M) and ``h`` (B, N) → (B, C, N): candidate c of element b is
        ``step(u[b, c], h[b])``, with the recurrent term W x computed once per element, not
        once per candidate (e.g. to evaluate every action of a control problem, whose
        action is an input, before committing to one).

        ``out`` (B, C, N), if given, receives the states and is returned; ``squares`` (B,
        C, N) receives their element-wise squares. Both may be column ranges of a wider
        feature matrix (e.g. x and x² of ``z = [u, x, u², x²]``, which the fused CPU kernel
        then writes in place); their rows must be evenly spaced.
        """
        E = self.instances
        B, C, M = u.shape
        operator = self.operator(live=self._needs_grad(u, h))
        shape = (E, -1, C, self.hidden_size)
        new = operator.candidates(
            u.reshape(E, -1, C, M),
            h.reshape(E, -1, self.hidden_size),
            None if out is None else out.view(shape),
            None if squares is None else squares.view(shape),
        )
        return new.reshape(B, C, self.hidden_size) if out is None else out

    def rest_state(
        self,
        u: torch.Tensor,
        *,
        instances: torch.Tensor | None = None,
        iterations: int = 30,
        tolerance: float | None = 1e-6,
        max_iterations: int = 10_000,
    ) -> torch.Tensor:
        r"""The fixed point of the update under an input held constant,

        .. math:: x^* = (1 - a\lambda)\,x^* + \lambda \tanh\big(W_{ih}[u, b] + W_{hh} x^*\big),

        i.e. the echo state of a history in which u never changed: the linearised fixed
        point clipped into the box ±1/a every fixed point lies in, refined by steps of the
        update (:mod:`torch_esn.rest` says how and how fast). Reservoirs with output
        feedback have none and are refused.

        Args:
            u: (B, M) inputs; element b uses instance b // k as in :meth:`step`, unless
                ``instances`` is given.
            instances: optional (B,) int64 instance indices, one per row of ``u`` (to
                compute the fixed points of a few elements only).
            iterations: refinement steps after the start, always taken.
            tolerance: then step until a step moves each state by at most this much; None:
                exactly ``iterations`` steps.
            max_iterations: the most steps in all.

        Returns:
            (B, N) states.
        """
        return _rest_state(
            self,
            u,
            instances=instances,
            iterations=iterations,
            tolerance=tolerance,
            max_iterations=max_iterations,
        )

    def forward(
        self,
        u: torch.Tensor,
        h0: torch.Tensor | None = None,
        feedback: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Run the reservoir over a sequence.

        Args:
            u: (B, T, M) inputs.
            h0: (B, N) initial state; zeros when omitted.
            feedback: (B, T, feedback_size), the fed-back output ŷ(t−1) at each step t
                (teacher forcing); required when ``feedback_size > 0``.

        Returns:
            ``(states, h_T)``: (B, T, N) states x(1..T) and the last state (B, N).
        """
        u, h0, feedback = self._sequence_inputs(u, h0, feedback)
        if u.shape[1] == 0:
            return u.new_zeros(u.shape[0], 0, self.hidden_size), h0
        states = self.operator(live=self._needs_grad(u, h0, feedback)).sequence(u, h0, feedback)
        return states, states[:, -1]

    def last_state(
        self,
        u: torch.Tensor,
        h0: torch.Tensor | None = None,
        feedback: torch.Tensor | None = None,
        *,
        budget: int = 1 << 26,
    ) -> torch.Tensor:
        """The state after the sequence u (B, T, M), (B, N), without keeping the (B, T, N)
        states: in one call of the fused kernel where it runs several sequences per instance
        together, otherwise in chunks of at most ``budget`` state values (and at least 16
        steps), each from the last state of the one before."""
        u, h0, feedback = self._sequence_inputs(u, h0, feedback)
        B, T, _ = u.shape
        if T == 0:
            return h0
        operator = self.operator(live=self._needs_grad(u, h0, feedback))
        h = operator.last_state(u, h0, feedback)
        if h is not None:
            return h
        chunk = max(16, budget // max(1, B * self.hidden_size))
        h = h0
        for start in range(0, T, chunk):
            part = slice(start, start + chunk)
            _, h = self(u[:, part], h, None if feedback is None else feedback[:, part])
        return h

    # ------------------------------------------------------------------ helpers
    def _sequence_inputs(self, u, h0, feedback):
        """u, h0 (zeros when None) and feedback checked against each other and the reservoir."""
        u = checks.tensor("u", u, ndim=3, last=self.input_size, like=self.recurrent_basis)
        B = u.shape[0]
        checks.batch_for_instances("u", B, self.instances)
        feedback = checks.feedback(feedback, u.shape[:-1], self.feedback_size, self.recurrent_basis)
        if h0 is None:
            h0 = u.new_zeros(B, self.hidden_size)
        else:
            h0 = checks.state("h0", h0, B, self.hidden_size, self.recurrent_basis)
        return u, h0, feedback

    def extra_repr(self) -> str:
        bias = None if self.input_bias is None else checks.short(self.input_bias)
        return (
            f"{self.input_size}, {self.hidden_size}, instances={self.instances}, "
            f"density={self.density}, distribution={self.distribution!r}, "
            f"input_bias={bias}, feedback_size={self.feedback_size}"
        )
