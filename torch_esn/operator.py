r"""The reservoir update as the tensors one version of the weights needs (thesis eq. 5.1–5.2).

.. math::

    x' = r \odot x + \lambda \odot \tanh(d + W x), \qquad
    d = W_{in}[u, b] + W_{back}\,\hat y, \qquad r = 1 - a\lambda

:class:`StepOperator` holds, for one version of a reservoir's weights and coefficients, the
tensors every step outside autograd uses: W dense and, where sparse products are cheaper, as
one block-diagonal CSR matrix over all instances; W_inᵀ, the constant bias drive, W_backᵀ and
the two coefficients r and λ. A reservoir builds it once per version (:func:`build_operator`)
and reuses it until a weight or coefficient changes, so per-step loops (closed loops,
controllers stepping one input at a time) do not rebuild products every step. The same CSR
arrays serve the fused CPU kernel.

Shapes: E instances, N units, M inputs, O fed-back outputs; batches are laid out
instance-major, (E, k, ·) for k elements per instance.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from . import _native
from .csr import CSR, prefer_dense, prefer_dense_blocks

# Below this many time steps the fused kernel's set-up is not worth it.
_NATIVE_MIN_STEPS = 16
_NATIVE_DTYPES = (torch.float32, torch.float64)


@dataclass(frozen=True)
class StepOperator:
    """The update's tensors for one version of a reservoir (no autograd).

    Attributes:
        weight: (E, N, N) applied recurrent weights W = α W₀ / |λ_max(W₀)|.
        csr: W as :class:`CSR` when sparse products are cheaper (:func:`prefer_dense`); the
            fused kernel's block path has its own rule (:meth:`block_csr`).
        input_t: (E, M, N) W_inᵀ without the bias column.
        bias: (E, 1, N) the constant drive b · W_in[:, bias].
        feedback_t: (E, O, N) W_backᵀ, or None.
        retention: (E,) r = 1 − aλ, the coefficient of x.
        leak_rate: (E,) λ, the coefficient of tanh(·).
        plain: every instance has λ = 1 and r = 0 (x' = tanh(·)).
        live: the tensors are attached to the autograd graph (no caching, no fused kernel).
    """

    weight: torch.Tensor
    csr: CSR | None
    input_t: torch.Tensor
    bias: torch.Tensor
    feedback_t: torch.Tensor | None
    retention: torch.Tensor
    leak_rate: torch.Tensor
    plain: bool
    decay: torch.Tensor = field(repr=False)
    live: bool = False
    _lazy: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def instances(self) -> int:
        return self.weight.shape[0]

    @property
    def hidden_size(self) -> int:
        return self.weight.shape[-1]

    def recurrent(self, h: torch.Tensor) -> torch.Tensor:
        """W x for states (E, k, N) → (E, k, N)."""
        E, k, N = h.shape
        if self.csr is None:
            return torch.bmm(h, self.weight.mT)
        if k == 1:
            return torch.mv(self.csr.block_diagonal, h.reshape(-1)).view(E, 1, N)
        columns = h.transpose(1, 2).reshape(E * N, k)  # the k elements of each instance
        return (self.csr.block_diagonal @ columns).view(E, N, k).transpose(1, 2)

    def drive(self, u: torch.Tensor, feedback: torch.Tensor | None = None) -> torch.Tensor:
        """d = W_in[u, b] + W_back ŷ for rows (E, R, M) (and (E, R, O)) → (E, R, N)."""
        d = torch.baddbmm(self.bias, u, self.input_t)
        if feedback is not None:
            d = d.baddbmm_(feedback, self.feedback_t)
        return d

    def advance(self, h: torch.Tensor, activation: torch.Tensor) -> torch.Tensor:
        """r x + λ tanh(activation) for states (E, k, N) and activations (E, k, …, N). Outside
        autograd, on the CPU, one fused call with the sequence kernels' tanh
        (:func:`torch_esn._native.leaky_advance`)."""
        if self._native_usable(activation, _NATIVE_DTYPES):
            return _native.leaky_advance(
                None if self.plain else h, activation, self.retention, self.leak_rate
            )
        if self.plain:
            return torch.tanh(activation)
        shape = (self.instances,) + (1,) * (activation.ndim - 1)
        extra = activation.ndim - h.ndim  # candidate axes between k and N
        h = h.reshape(*h.shape[:2], *(1,) * extra, h.shape[-1])
        return self.retention.view(shape) * h + self.leak_rate.view(shape) * torch.tanh(activation)

    def step(
        self, u: torch.Tensor, h: torch.Tensor, feedback: torch.Tensor | None = None
    ) -> torch.Tensor:
        """One update of (E, k, ·) rows: u (E, k, M), h (E, k, N) → (E, k, N). Without
        feedback, outside autograd, on the CPU, one fused call (:meth:`candidates`)."""
        if feedback is None and self._native_usable(u, _NATIVE_DTYPES):
            return self.candidates(u.unsqueeze(2), h).squeeze(2)
        return self.advance(h, self.drive(u, feedback) + self.recurrent(h))

    def candidates(
        self,
        u: torch.Tensor,
        h: torch.Tensor,
        out: torch.Tensor | None = None,
        squares: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Next states for C candidate inputs per state: u (E, k, C, M), h (E, k, N) →
        (E, k, C, N), the recurrent term W x computed once per state. Outside autograd, on
        the CPU, the whole update is one fused call
        (:func:`torch_esn._native.leaky_candidates`; with sparse weights each candidate is
        bit for bit the step the fused sequence kernel takes). ``out`` (E, k, C, N), if
        given, receives the states (and is returned), ``squares`` their squares."""
        E, k, C, M = u.shape
        if self._native_usable(u, _NATIVE_DTYPES) and h.dtype == u.dtype:
            return _native.leaky_candidates(
                h,
                u,
                *self._native_candidate_inputs(),
                self.weight,
                self.csr,
                self.retention,
                self.leak_rate,
                out=out,
                squares=squares,
            )
        recurrent = self.recurrent(h)
        drive = torch.baddbmm(self.bias, u.reshape(E, k * C, M), self.input_t)
        new = self.advance(h, drive.view(E, k, C, -1) + recurrent.unsqueeze(2))
        if out is not None:
            new = out.copy_(new)
        if squares is not None:
            torch.mul(new, new, out=squares)
        return new

    def sequence(
        self, u: torch.Tensor, h0: torch.Tensor, feedback: torch.Tensor | None = None
    ) -> torch.Tensor:
        """States x(1..T) for a sequence u (B, T, M) from h0 (B, N), feedback (B, T, O) →
        (B, T, N). Outside autograd, on the CPU, the fused kernel runs the whole recurrence
        in one call (:mod:`torch_esn._native`); otherwise one torch step per time step."""
        B, T, _ = u.shape
        E, N = self.instances, self.hidden_size
        if self._native_ready(u, T):
            return self._native_sequence(u, h0, feedback)
        fb = None if feedback is None else feedback.reshape(E, -1, feedback.shape[-1])
        drive = self.drive(u.reshape(E, -1, u.shape[-1]), fb).view(E, -1, T, N)
        h, steps = h0.reshape(E, -1, N), []
        # unbind, not drive[:, :, t]: a slice's backward writes a whole drive of zeros per step
        for d in drive.unbind(2):
            h = self.advance(h, d + self.recurrent(h))
            steps.append(h)
        return torch.stack(steps, dim=2).reshape(B, T, N)

    def last_state(
        self, u: torch.Tensor, h0: torch.Tensor, feedback: torch.Tensor | None = None
    ) -> torch.Tensor | None:
        """x(T) (B, N) for a sequence u (B, T, M) from h0 (B, N), computed without storing
        x(1..T−1) where the fused kernel's block path can (several elements per instance,
        :func:`torch_esn._native.runs_blocks`); None where it cannot."""
        B, T, _ = u.shape
        if not (self._native_ready(u, T) and _native.runs_blocks(B, self.instances)):
            return None
        return self._native_sequence(u, h0, feedback, last_only=True)

    def pooled(
        self, u: torch.Tensor, h0: torch.Tensor | None, lengths: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor] | None:
        """``(Σ_{t ≤ T_b} x(t), x(T_b))`` (B, N) each for sequences u (B, T, M) padded after
        lengths T_b (B,) from h0 (B, N; zeros for None), each run only to its own end and no
        (B, T, N) states stored, in one call of the fused kernel's block path
        (:func:`torch_esn._native.leaky_pooled`); None where that path cannot run (a graph,
        a GPU, too few sequences per instance)."""
        B = u.shape[0]
        if not (self._native_usable(u, _NATIVE_DTYPES) and _native.runs_blocks(B, self.instances)):
            return None
        return _native.leaky_pooled(
            u,
            self.input_t.mT,
            self.bias[:, 0],
            self.weight,
            self.block_csr(),
            self.retention,
            self.leak_rate,
            h0,
            lengths,
        )

    def _native_usable(self, x: torch.Tensor, dtypes: tuple) -> bool:
        """Whether the fused kernel may take ``x``: no graph, a CPU tensor of ``dtypes``."""
        return (
            not self.live
            and not x.requires_grad
            and x.device.type == "cpu"
            and x.dtype in dtypes
            and x.dtype == self.weight.dtype
            and _native.available()
        )

    def _native_ready(self, u: torch.Tensor, steps: int) -> bool:
        return steps >= _NATIVE_MIN_STEPS and self._native_usable(u, _NATIVE_DTYPES)

    def _native_candidate_inputs(self) -> tuple[torch.Tensor, torch.Tensor]:
        """W_inᵀ (E, M, N) and the bias drive (E, N), contiguous, as the candidate kernel
        takes them."""
        if "native_candidate_inputs" not in self._lazy:
            self._lazy["native_candidate_inputs"] = (
                self.input_t.contiguous(),
                self.bias[:, 0].contiguous(),
            )
        return self._lazy["native_candidate_inputs"]

    def block_csr(self) -> CSR | None:
        """W as :class:`CSR` for the fused kernel's block path (several states per
        instance), where sparse products pay at higher densities
        (:func:`~torch_esn.csr.prefer_dense_blocks`); None for dense. Built on first use."""
        if self.csr is not None:
            return self.csr
        if "block_csr" not in self._lazy:
            E, N = self.instances, self.hidden_size
            nonzeros = int(torch.count_nonzero(self.weight))
            dense = prefer_dense_blocks(E, N, nonzeros)
            self._lazy["block_csr"] = None if dense else CSR.from_dense(self.weight)
        return self._lazy["block_csr"]

    def _native_sequence(self, u, h0, feedback, last_only: bool = False) -> torch.Tensor:
        blocks = _native.runs_blocks(u.shape[0], self.instances)
        columns, weights = [u], [self.input_t.mT]
        if feedback is not None:
            columns.append(feedback)
            weights.append(self.feedback_t.mT)
        return _native.leaky_sequence(
            torch.cat(columns, -1) if len(columns) > 1 else u,
            torch.cat(weights, -1) if len(weights) > 1 else weights[0],
            self.bias[:, 0],
            self.weight,
            self.block_csr() if blocks else self.csr,
            self.retention,
            self.leak_rate,
            h0,
            last_only=last_only,
        )

    def linear_rest(self) -> torch.Tensor:
        """(aI − W)⁻¹ per instance, (E, N, N): the fixed point of the linearised update
        x = (1 − aλ) x + λ (d + W x) is (aI − W)⁻¹ d. Computed on first use."""
        if "linear_rest" not in self._lazy:
            eye = torch.eye(self.hidden_size, dtype=self.weight.dtype, device=self.weight.device)
            shifted = self.decay[:, None, None] * eye - self.weight
            self._lazy["linear_rest"] = torch.linalg.inv(shifted)
        return self._lazy["linear_rest"]


def build_operator(
    weight: torch.Tensor,
    input_weight: torch.Tensor,
    input_size: int,
    input_bias: torch.Tensor | None,
    feedback_weight: torch.Tensor | None,
    decay: torch.Tensor,
    leak_rate: torch.Tensor,
    *,
    live: bool = False,
) -> StepOperator:
    """The :class:`StepOperator` of applied weights W (E, N, N), W_in (E, N, M[+1]) with the
    bias column last when ``input_bias`` (E,) is given, W_back (E, N, O) and coefficients
    a, λ.

    By default the tensors are detached and the operator may be cached. ``live=True`` keeps
    them attached to the graph for backpropagation through the update (dense products, and no
    λ = 1 shortcut, so a learnable λ gets its gradient)."""
    if not live:
        with torch.no_grad():
            return _detached(
                weight, input_weight, input_size, input_bias, feedback_weight, decay, leak_rate
            )
    E, _, N = weight.shape
    bias = (
        input_weight.new_zeros(E, 1, N)
        if input_bias is None
        else (input_bias[:, None] * input_weight[..., input_size]).unsqueeze(1)
    )
    return StepOperator(
        weight=weight,
        csr=None,
        input_t=input_weight[..., :input_size].mT,
        bias=bias,
        feedback_t=None if feedback_weight is None else feedback_weight.mT,
        retention=1.0 - decay * leak_rate,
        leak_rate=leak_rate,
        plain=False,
        decay=decay,
        live=True,
    )


def _detached(weight, input_weight, input_size, input_bias, feedback_weight, decay, leak_rate):
    weight = weight.detach()
    E, N, _ = weight.shape
    csr = None
    if weight.device.type == "cpu":  # the cost model is the CPU's; GPUs take dense products
        nonzeros = int(torch.count_nonzero(weight))
        if not prefer_dense(E, N, nonzeros, weight.element_size()):
            csr = CSR.from_dense(weight)
    input_weight = input_weight.detach()
    if input_bias is None:
        bias = input_weight.new_zeros(E, 1, N)
    else:
        bias = (input_bias.detach()[:, None] * input_weight[..., input_size]).unsqueeze(1)
    retention = (1.0 - decay * leak_rate).detach()
    leak_rate = leak_rate.detach()
    return StepOperator(
        weight=weight,
        csr=csr,
        input_t=input_weight[..., :input_size].mT.contiguous(),
        bias=bias,
        feedback_t=None if feedback_weight is None else feedback_weight.detach().mT.contiguous(),
        retention=retention,
        leak_rate=leak_rate,
        plain=bool((retention == 0).all() and (leak_rate == 1).all()),
        decay=decay.detach(),
    )
