"""The echo-state reservoir: random sparse weights and the leaky-integrator update."""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Sequence

import torch
from torch import nn

from . import _checks, _native, weights
from .weights import DISTRIBUTIONS, sparse_random

LEARNABLE = ("spectral_radius", "leak_rate", "input_scale")

# Below this many time steps the fused kernel's set-up (CSR conversion) is not worth it.
_NATIVE_MIN_STEPS = 16


class Reservoir(nn.Module):
    r"""Leaky-integrator echo-state reservoir (thesis eq. 3.9, 5.1–5.2; SPEC §1).

    .. math::

        x(t) = (1 - a\lambda)\,x(t-1)
               + \lambda \tanh\big(W_{in}\,[u(t), b] + W\,x(t-1) + W_{back}\,\hat y(t-1)\big)

    with :math:`W = \alpha\,W_0 / |\lambda_{max}(W_0)|` for a sparse random :math:`W_0`
    of density ρ and :math:`W_{in} = \sigma_{in} V` for a sparse random :math:`V` with
    entries in [−1, 1]. The coefficients come in two equivalent forms:

    * ``leak_rate=λ`` (and ``leak=1``): the common leaky ESN ``x ← (1−λ)x + λ tanh(·)``;
      ``leak_rate=1`` is the plain ESN of eq. 3.9;
    * the thesis's ``time_constant=C``, ``leak=a``, ``dt=Δt``: λ = Δt / C, giving
      ``x ← (1 − aΔt/C) x + (Δt/C) tanh(·)`` (eq. 5.1–5.2).

    Shapes: inputs ``u`` are (B, T, input_size), one step (B, input_size); the state is
    (B, hidden_size); feedback ŷ(t−1) is (B, T, feedback_size) or (B, feedback_size).

    **Instances.** ``instances=E`` holds E independent random reservoirs (their own weights
    and coefficients) stepped as one tensor program. A batch of B = k·E elements is laid
    out instance-major: element b uses instance b // k (so with B = E, element b uses
    instance b, and k > 1 runs k sequences, e.g. disturbed rollouts, per reservoir).
    With E = 1 any batch size shares the one reservoir. Instance e is
    drawn from seed ``seed + e`` (or ``seed[e]`` when a sequence is given), so it equals a
    single reservoir built with that seed.

    Args:
        input_size: M, size of u(t) (without the bias input).
        hidden_size: N, number of reservoir units.
        spectral_radius: α, the spectral radius after scaling (scalar or one per instance).
        density: ρ, fraction of nonzero recurrent weights, in (0, 1].
        distribution: recurrent nonzeros from ``"binary"`` {−1, +1} (thesis), ``"uniform"``
            U[−1, 1] or ``"normal"``.
        input_scale: σ_in; input weights are U[−σ_in, σ_in] (scalar or per instance).
        input_density: fraction of nonzero input weights, in (0, 1].
        input_bias: b, a constant input appended to u(t) with its own input weights
            (0.2 in the thesis's RL experiments); ``None`` for none.
        feedback_size: size of the fed-back output ŷ(t−1); 0 for no feedback.
        feedback_scale, feedback_density: scale and density of W_back (uniform entries).
        leak_rate: λ (scalar or per instance). Mutually exclusive with ``time_constant``.
        time_constant, dt: the thesis's C and Δt; λ = dt / time_constant.
        leak: a, the decay coefficient multiplying λ in the retained part (default 1).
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
        input_bias: float | None = None,
        feedback_size: int = 0,
        feedback_scale: float = 1.0,
        feedback_density: float = 1.0,
        leak_rate: float | Sequence[float] | None = None,
        time_constant: float | None = None,
        dt: float | None = None,
        leak: float = 1.0,
        instances: int = 1,
        learnable: Iterable[str] = (),
        seed: int | Sequence[int] | None = None,
        generator: torch.Generator | None = None,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__()
        self.input_size = _checks.positive_int("input_size", input_size)
        self.hidden_size = _checks.positive_int("hidden_size", hidden_size)
        self.instances = _checks.positive_int("instances", instances)
        self.feedback_size = _checks.non_negative_int("feedback_size", feedback_size)
        self.density = _checks.density("density", density)
        self.input_density = _checks.density("input_density", input_density)
        self.feedback_density = _checks.density("feedback_density", feedback_density)
        self.distribution = _checks.choice("distribution", distribution, DISTRIBUTIONS)
        self.input_bias = (
            None if input_bias is None else _checks.finite_number("input_bias", input_bias)
        )
        learnable = tuple(learnable)
        for name in learnable:
            _checks.choice("learnable", name, LEARNABLE)
        if seed is not None and generator is not None:
            raise ValueError("give either seed or generator, not both")

        rate = _leak_rate(leak_rate, time_constant, dt)
        E = self.instances
        coefficients = {
            "spectral_radius": _checks.per_instance("spectral_radius", spectral_radius, E),
            "leak_rate": _checks.per_instance("leak_rate", rate, E),
            "input_scale": _checks.per_instance("input_scale", input_scale, E),
        }
        self.register_buffer("leak", _checks.per_instance("leak", leak, E))
        for name, value in coefficients.items():
            if name in learnable:
                self.register_parameter(name, nn.Parameter(value))
            else:
                self.register_buffer(name, value)

        recurrent, inputs, feedback = [], [], []
        columns = self.input_size + (self.input_bias is not None)
        for g in _generators(seed, generator, E):
            unit = sparse_random(hidden_size, hidden_size, self.density, distribution, generator=g)
            radius = weights.spectral_radius(unit)
            if radius < 1e-9:  # numerically nilpotent
                raise ValueError(
                    f"the random recurrent matrix (hidden_size={hidden_size}, "
                    f"density={self.density}) is nilpotent (spectral radius 0); "
                    "increase density or hidden_size"
                )
            recurrent.append(unit / radius)
            inputs.append(sparse_random(hidden_size, columns, self.input_density, generator=g))
            if self.feedback_size:
                w = sparse_random(
                    hidden_size, self.feedback_size, self.feedback_density, generator=g
                )
                feedback.append(w * feedback_scale)
        # Unit-radius recurrent weights and unit-scale input weights, (E, N, N) and (E, N, M').
        self.register_buffer("weight_hh", torch.stack(recurrent))
        self.register_buffer("weight_ih", torch.stack(inputs))
        self.register_buffer("weight_fb", torch.stack(feedback) if feedback else None)
        self.to(device=device, dtype=dtype or torch.get_default_dtype())

    # ------------------------------------------------------------------ weights
    @property
    def recurrent_weight(self) -> torch.Tensor:
        """W = α W₀ / |λ_max(W₀)|, shape (E, N, N).

        Outside autograd the product is cached until W₀ or α change (in-place edits bump
        their version counters), so step-by-step loops do not rebuild it every step."""
        if torch.is_grad_enabled() and self.spectral_radius.requires_grad:
            return self.spectral_radius[:, None, None] * self.weight_hh
        key = _version_key(self.weight_hh, self.spectral_radius)
        if getattr(self, "_weight_key", None) != key:
            self._weight_cache = (self.spectral_radius[:, None, None] * self.weight_hh).detach()
            self._weight_key = key
        return self._weight_cache

    @property
    def input_weight(self) -> torch.Tensor:
        """W_in = σ_in V, shape (E, N, M) or (E, N, M + 1) with the bias column last."""
        return self.input_scale[:, None, None] * self.weight_ih

    @property
    def retain(self) -> torch.Tensor:
        """Coefficient of x(t−1): 1 − aλ, shape (E,)."""
        return 1.0 - self.leak * self.leak_rate

    # ------------------------------------------------------------------ state
    def initial_state(self, batch_size: int | None = None) -> torch.Tensor:
        """The zero state (thesis ch. 5.1.5), shape (B, N); B defaults to ``instances``."""
        batch = self.instances if batch_size is None else batch_size
        _checks.batch_for_instances("batch_size", batch, self.instances)
        return self.weight_hh.new_zeros(batch, self.hidden_size)

    def reset(self, h: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """Return ``h`` with the rows selected by the boolean ``mask`` (B,) set to zero."""
        h = _checks.tensor("h", h, ndim=2, last=self.hidden_size, like=self.weight_hh)
        if mask is None:
            return torch.zeros_like(h)
        if (
            not isinstance(mask, torch.Tensor)
            or mask.shape != h.shape[:1]
            or mask.dtype != torch.bool
        ):
            got = tuple(mask.shape) if isinstance(mask, torch.Tensor) else type(mask).__name__
            raise ValueError(f"mask must be a bool tensor of shape ({h.shape[0]},), got {got}")
        return h.masked_fill(mask.to(h.device).unsqueeze(-1), 0.0)

    # ------------------------------------------------------------------ update
    def drive(self, u: torch.Tensor, feedback: torch.Tensor | None = None) -> torch.Tensor:
        """The input drive W_in [u, b] + W_back ŷ for every step, (B, T, N) or (B, N)."""
        E, N = self.instances, self.hidden_size
        weight = self.input_weight
        shape = (*u.shape[:-1], N)
        rows = u.reshape(E, -1, u.shape[-1])  # (E, k·T, M): element b → instance b // k
        pre = torch.bmm(rows, weight[..., : self.input_size].mT)
        if self.input_bias is not None:
            pre = pre + self.input_bias * weight[:, None, :, self.input_size]
        if feedback is not None:
            pre = pre + torch.bmm(feedback.reshape(E, -1, self.feedback_size), self.weight_fb.mT)
        return pre.reshape(shape)

    def step(
        self, u: torch.Tensor, h: torch.Tensor, feedback: torch.Tensor | None = None
    ) -> torch.Tensor:
        """One update: u (B, M), h (B, N), feedback (B, feedback_size) → new state (B, N)."""
        u = _checks.tensor("u", u, ndim=2, last=self.input_size, like=self.weight_hh)
        h = _checks.tensor("h", h, ndim=2, last=self.hidden_size, like=self.weight_hh)
        if h.shape[0] != u.shape[0]:
            raise ValueError(f"h has batch size {h.shape[0]} but u has {u.shape[0]}")
        _checks.batch_for_instances("u", u.shape[0], self.instances)
        feedback = self._check_feedback(feedback, u.shape[:-1])
        return self._update(self.drive(u, feedback), h, self.recurrent_weight)

    def unchecked_step(
        self,
        u: torch.Tensor,
        h: torch.Tensor,
        feedback: torch.Tensor | None = None,
        weight: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """:meth:`step` without argument checks, for loops that checked their inputs once
        (closed-loop generation, RL critics). ``weight`` may pass a precomputed
        :attr:`recurrent_weight`. A diverging closed loop yields inf/NaN here, not an error."""
        weight = self.recurrent_weight if weight is None else weight
        return self._update(self.drive(u, feedback), h, weight)

    def candidate_steps(self, u: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """Tentative next states for C candidate inputs from one state each (no checks).

        ``u`` (B, C, M) and ``h`` (B, N) → (B, C, N): candidate c of element b is
        ``step(u[b, c], h[b])``, with the recurrent term W h computed once per element, not
        once per candidate (an RL critic evaluates every action this way each step).
        Outside autograd the weights are taken from a cache (:meth:`_step_operator`): a
        sparse W is applied as one block-diagonal CSR product over all instances."""
        E, N = self.instances, self.hidden_size
        B, C, M = u.shape
        k = B // E
        if torch.is_grad_enabled():
            recurrent = torch.bmm(h.reshape(E, -1, N), self.recurrent_weight.mT)
            drive = self.drive(u).reshape(E, k, C, N)
        else:
            operator, input_t, bias, plain = self._step_operator()
            if operator is None:
                recurrent = torch.bmm(h.reshape(E, k, N), self.recurrent_weight.mT)
            elif k == 1:
                recurrent = torch.mv(operator, h.reshape(-1)).view(E, 1, N)
            else:  # columns are the k elements of each instance
                columns = h.reshape(E, k, N).transpose(1, 2).reshape(E * N, k)
                recurrent = (operator @ columns).view(E, N, k).transpose(1, 2)
            drive = torch.baddbmm(bias, u.reshape(E, k * C, M), input_t).view(E, k, C, N)
        activation = drive + recurrent.reshape(E, k, 1, N)
        if not torch.is_grad_enabled() and plain:  # leak rate 1: x(t+1) = tanh(·)
            return torch.tanh(activation).reshape(B, C, N)
        retain = self.retain.view(E, 1, 1, 1)
        rate = self.leak_rate.view(E, 1, 1, 1)
        new = retain * h.reshape(E, k, 1, N) + rate * torch.tanh(activation)
        return new.reshape(B, C, N)

    def rest_state(
        self,
        u: torch.Tensor,
        *,
        instances: torch.Tensor | None = None,
        iterations: int = 30,
    ) -> torch.Tensor:
        r"""The state the reservoir comes to rest at under an input held constant: the
        fixed point of the update,

        .. math:: x^* = (1 - a\lambda)\,x^* + \lambda \tanh\big(W_{in}[u, b] + W x^*\big),

        i.e. the echo state of a history in which u never changed. Starting an episode
        there, rather than at zero, keeps the first steps from looking like a jump of the
        input from 0 to u (for a system that starts at rest, as Mountain Car's ẋ₀ = 0).

        It starts from the fixed point of the linearised update (tanh z ≈ z),
        (aI − W)⁻¹ W_in[u, b], cached per instance, and refines it with ``iterations``
        steps of the update itself; each step shrinks the error by about
        1 − λ(a − ρ(W)·tanh′). (With N = 100, α = 0.9 and the RL critic's inputs, 10 steps
        leave errors of a few 1e-2, 30 steps below 1e-3.) The linearised start is a
        constant for autograd. Reservoirs with output feedback have no input-only rest
        state and are refused.

        Args:
            u: (B, M) inputs; element b uses instance b // k as in :meth:`step`, unless
                ``instances`` is given.
            instances: optional (B,) int64 instance indices, one per row of ``u`` (to
                compute the rest states of a few elements only).
            iterations: refinement steps after the linearised start.

        Returns:
            (B, N) rest states.
        """
        if self.feedback_size:
            raise ValueError("rest_state needs a reservoir without output feedback")
        iterations = _checks.non_negative_int("iterations", iterations)
        u = _checks.tensor("u", u, ndim=2, last=self.input_size, like=self.weight_hh)
        if instances is not None:  # one "instance" per row: the rows' own weights, gathered
            instances = self._check_instances(instances, u.shape[0])
            E, k = len(instances), 1
        else:
            _checks.batch_for_instances("u", u.shape[0], self.instances)
            E, k = self.instances, u.shape[0] // self.instances

        def select(t: torch.Tensor) -> torch.Tensor:
            return t if instances is None else t.index_select(0, instances)

        w_in = select(self.input_weight)  # (E, N, M')
        drive = torch.bmm(u.reshape(E, k, -1), w_in[..., : self.input_size].mT)  # (E, k, N)
        if self.input_bias is not None:
            drive = drive + self.input_bias * w_in[..., self.input_size].unsqueeze(1)
        x = torch.bmm(drive.detach(), select(self._linear_rest_operator()).mT)
        weight_t = select(self.recurrent_weight).mT
        plain_update = self._step_operator()[3]  # every instance: x ← tanh(·)
        if not torch.is_grad_enabled() and plain_update:
            for _ in range(iterations):
                x = torch.baddbmm(drive, x, weight_t).tanh_()
        else:
            retain = select(self.retain)[:, None, None]
            rate = select(self.leak_rate)[:, None, None]
            for _ in range(iterations):
                x = retain * x + rate * torch.tanh(torch.baddbmm(drive, x, weight_t))
        return x.reshape(u.shape[0], self.hidden_size)

    def _check_instances(self, instances, rows: int) -> torch.Tensor:
        if (
            not isinstance(instances, torch.Tensor)
            or instances.shape != (rows,)
            or instances.dtype != torch.int64
        ):
            got = (
                f"{instances.dtype} of shape {tuple(instances.shape)}"
                if isinstance(instances, torch.Tensor)
                else type(instances).__name__
            )
            raise ValueError(f"instances must be an int64 tensor of shape ({rows},), got {got}")
        if rows and not (0 <= int(instances.min()) and int(instances.max()) < self.instances):
            raise ValueError(
                f"instances must lie in [0, {self.instances}), got values "
                f"{int(instances.min())}…{int(instances.max())}"
            )
        return instances

    def _linear_rest_operator(self) -> torch.Tensor:
        """(aI − W)⁻¹ per instance, (E, N, N): the rest state of the linearised update for
        a drive d is (aI − W)⁻¹ d. Rebuilt only when W or a change."""
        key = _version_key(self.weight_hh, self.spectral_radius, self.leak)
        if getattr(self, "_rest_key", None) != key:
            with torch.no_grad():
                eye = torch.eye(
                    self.hidden_size, dtype=self.weight_hh.dtype, device=self.weight_hh.device
                )
                shifted = self.leak[:, None, None] * eye - self.recurrent_weight
                self._rest_cache = torch.linalg.inv(shifted)
            self._rest_key = key
        return self._rest_cache

    def _step_operator(self):
        """Weights for steps outside autograd, rebuilt only when a parameter changes:
        the block-diagonal CSR form of W over all instances (None when W is dense enough
        that a batched dense product is faster), W_inᵀ (E, M, N), the bias drive
        (E, 1, N), and whether every instance has leak rate 1 (a plain tanh update)."""
        parts = (
            self.weight_hh,
            self.spectral_radius,
            self.weight_ih,
            self.input_scale,
            self.leak_rate,
            self.leak,
        )
        key = _version_key(*parts)
        if getattr(self, "_operator_key", None) != key:
            with torch.no_grad():
                weight = self.recurrent_weight
                operator = None
                if self.density <= 0.1:
                    operator = _block_diagonal_csr(weight)
                w_in = self.input_weight
                input_t = w_in[..., : self.input_size].mT.contiguous()
                if self.input_bias is None:
                    bias = w_in.new_zeros(self.instances, 1, self.hidden_size)
                else:
                    bias = (self.input_bias * w_in[..., self.input_size]).unsqueeze(1)
                plain = bool((self.retain == 0).all() and (self.leak_rate == 1).all())
            self._operator_cache = (operator, input_t, bias, plain)
            self._operator_key = key
        return self._operator_cache

    def _update(self, pre: torch.Tensor, h: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
        E, N = self.instances, self.hidden_size
        h_e = h.reshape(E, -1, N)  # (E, k, N)
        activation = torch.baddbmm(pre.reshape(E, -1, N), h_e, weight.mT)
        retain, rate = self.retain[:, None, None], self.leak_rate[:, None, None]
        return (retain * h_e + rate * torch.tanh(activation)).reshape(h.shape)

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
        u = _checks.tensor("u", u, ndim=3, last=self.input_size, like=self.weight_hh)
        B, T, _ = u.shape
        _checks.batch_for_instances("u", B, self.instances)
        feedback = self._check_feedback(feedback, u.shape[:-1])
        if h0 is None:
            h0 = u.new_zeros(B, self.hidden_size)
        else:
            h0 = _checks.tensor("h0", h0, ndim=2, last=self.hidden_size, like=self.weight_hh)
            if h0.shape[0] != B:
                raise ValueError(f"h0 has batch size {h0.shape[0]} but u has {B}")
        if T == 0:
            return u.new_zeros(B, 0, self.hidden_size), h0

        weight = self.recurrent_weight
        if self._can_use_native(T, u, h0, feedback):
            states = self._native_forward(u, feedback, h0, weight)
        else:
            pre = self.drive(u, feedback)
            h, steps = h0, []
            for t in range(T):
                h = self._update(pre[:, t], h, weight)
                steps.append(h)
            states = torch.stack(steps, dim=1)
        return states, states[:, -1]

    # ------------------------------------------------------------------ helpers
    def _check_feedback(self, feedback, leading) -> torch.Tensor | None:
        if self.feedback_size == 0:
            if feedback is not None:
                raise ValueError("feedback was given but the reservoir has feedback_size=0")
            return None
        if feedback is None:
            raise ValueError(
                f"feedback is required: the reservoir has feedback_size={self.feedback_size}"
            )
        feedback = _checks.tensor(
            "feedback",
            feedback,
            ndim=len(leading) + 1,
            last=self.feedback_size,
            like=self.weight_hh,
        )
        if feedback.shape[:-1] != leading:
            raise ValueError(
                f"feedback must have leading shape {tuple(leading)} like u, "
                f"got {tuple(feedback.shape)}"
            )
        return feedback

    def _can_use_native(self, steps: int, *tensors: torch.Tensor | None) -> bool:
        needs_grad = torch.is_grad_enabled() and (
            any(t is not None and t.requires_grad for t in tensors)
            or any(p.requires_grad for p in self.parameters())
        )
        return (
            not needs_grad
            and steps >= _NATIVE_MIN_STEPS
            and self.weight_hh.device.type == "cpu"
            and self.weight_hh.dtype in (torch.float32, torch.float64)
            and _native.available()
        )

    def _native_forward(self, u, feedback, h0, weight) -> torch.Tensor:
        input_weight = self.input_weight.detach()
        columns, weights = [u], [input_weight[..., : self.input_size]]
        if feedback is not None:
            columns.append(feedback)
            weights.append(self.weight_fb)
        if self.input_bias is None:
            bias = input_weight.new_zeros(self.instances, self.hidden_size)
        else:
            bias = self.input_bias * input_weight[..., self.input_size]
        return _native.leaky_sequence(
            torch.cat(columns, -1) if len(columns) > 1 else u,
            torch.cat(weights, -1) if len(weights) > 1 else weights[0],
            bias,
            weight.detach(),
            self.retain.detach(),
            self.leak_rate.detach(),
            h0,
        )

    def extra_repr(self) -> str:
        return (
            f"{self.input_size}, {self.hidden_size}, instances={self.instances}, "
            f"density={self.density}, distribution={self.distribution!r}, "
            f"input_bias={self.input_bias}, feedback_size={self.feedback_size}"
        )


def _leak_rate(leak_rate, time_constant, dt):
    if time_constant is None:
        if dt is not None:
            raise ValueError("dt is only used with time_constant; give leak_rate instead")
        return 1.0 if leak_rate is None else leak_rate
    if leak_rate is not None:
        raise ValueError("give either leak_rate or time_constant (with dt), not both")
    time_constant = _checks.finite_number("time_constant", time_constant)
    if time_constant <= 0:
        raise ValueError(f"time_constant must be positive, got {time_constant}")
    dt = _checks.finite_number("dt", 1.0 if dt is None else dt)
    if dt <= 0:
        raise ValueError(f"dt must be positive, got {dt}")
    return dt / time_constant


def _generators(seed, generator, instances):
    if generator is not None:
        return [generator] * instances
    if seed is None:
        seeds = [int(torch.randint(0, 2**62, (1,)).item()) + e for e in range(instances)]
    elif isinstance(seed, int) and not isinstance(seed, bool):
        seeds = [seed + e for e in range(instances)]
    elif isinstance(seed, Sequence) and len(seed) == instances:
        seeds = [int(s) for s in seed]
    else:
        raise ValueError(f"seed must be an int or a sequence of {instances} ints, got {seed!r}")
    return [torch.Generator().manual_seed(s) for s in seeds]


def _version_key(*tensors: torch.Tensor) -> tuple:
    """Identifies the contents of tensors for a cache: storage, in-place edit count (the
    version counter), dtype and device."""
    return tuple((t.data_ptr(), t._version, t.dtype, t.device) for t in tensors)


def _block_diagonal_csr(weight: torch.Tensor) -> torch.Tensor:
    """The (E·N, E·N) block-diagonal matrix of E weight matrices (E, N, N), as CSR.

    Indices are int32 where they fit: the CPU sparse kernels convert int64 indices to int32
    on every product otherwise."""
    E, N, _ = weight.shape
    e, i, j = weight.nonzero(as_tuple=True)  # row-major order: sorted by (e, i)
    rows = e * N + i
    index = torch.int32 if E * N < 2**31 and len(rows) < 2**31 else torch.int64
    counts = torch.bincount(rows, minlength=E * N)
    crow = torch.cat([counts.new_zeros(1), counts.cumsum(0)]).to(index)
    with warnings.catch_warnings():  # torch flags its sparse CSR support as beta
        warnings.simplefilter("ignore", UserWarning)
        return torch.sparse_csr_tensor(
            crow, (e * N + j).to(index), weight[e, i, j], (E * N, E * N), check_invariants=False
        )
