r"""The tuned reservoir's recurrence over a whole sequence, with its backward pass written
out: one autograd node for T steps instead of half a dozen a step.

.. math:: a_t = d_t + \alpha\,W_0 x_{t-1},\qquad y_t = \tanh a_t,\qquad
          x_t = r\,x_{t-1} + \lambda\,y_t

for drives :math:`d_t` (E, N), per-instance radius α, retention r and leak λ. Given
:math:`g_t = \partial L/\partial x_t` (the loss's own, plus what flows back from
:math:`x_{t+1}`), the backward recurrence runs from the end,

.. math:: \delta_t = \lambda\,(1 - y_t^2)\,g_t,\qquad
          \frac{\partial L}{\partial x_{t-1}} \mathrel{+}= r\,g_t + \alpha\,W_0^\top\delta_t,

and the coefficients' gradients are sums over every step, accumulated as it goes:
:math:`\partial L/\partial d_t = \delta_t`, :math:`\partial L/\partial\alpha = \sum_t
\delta_t\cdot W_0 x_{t-1}`, :math:`\partial L/\partial r = \sum_t g_t\cdot x_{t-1}`,
:math:`\partial L/\partial\lambda = \sum_t g_t\cdot y_t`. The products by :math:`W_0` and
:math:`W_0^\top` are sparse (compressed rows) where :func:`torch_esn.csr.prefer_dense` says
that is cheaper — the reservoir's own rule — and E dense products otherwise; sparse ones
on CPU tensors run both passes in the fused kernel (``torch_esn/_native/tuned.c``).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass

import torch

from .. import checks
from .._native import tuned as native
from ..csr import CSR, prefer_dense


class RecurrentProducts:
    """Products of states by the fixed bases :math:`W_0` (E, N, N) and :math:`W_0^\\top`,
    for rows (E, N) or sequences of rows (E, T, N): dense batched products, or one
    block-diagonal CSR product over all E instances."""

    def __init__(self, basis: torch.Tensor) -> None:
        E, N, _ = basis.shape
        self.instances, self.hidden_size = E, N
        nonzeros = int(torch.count_nonzero(basis))
        self.dense = prefer_dense(E, N, nonzeros, basis.element_size())
        if self.dense:
            self.basis, self.basis_t = basis, basis.mT
            self.csr = self.csr_t = None
        else:
            with warnings.catch_warnings():  # torch flags its sparse CSR support as beta
                warnings.simplefilter("ignore", UserWarning)
                self.csr = CSR.from_dense(basis)
                self.csr_t = CSR.from_dense(basis.mT.contiguous())
            self.basis, self.basis_t = self.csr.block_diagonal, self.csr_t.block_diagonal

    def times(self, x: torch.Tensor) -> torch.Tensor:
        """Rows of :math:`W_0 x` for rows x (E, N) or (E, T, N)."""
        return self._product(self.basis, self.basis_t, x)

    def transposed_times(self, x: torch.Tensor) -> torch.Tensor:
        """Rows of :math:`W_0^\\top x` for rows x (E, N) or (E, T, N)."""
        return self._product(self.basis_t, self.basis, x)

    def rows(self, x: torch.Tensor) -> torch.Tensor:
        """Rows of :math:`W_0 x` for rows x (E, k, N), differentiable in x."""
        return _Product.apply(x, self)

    def _product(self, matrix, matrix_t, x):
        E, N = self.instances, self.hidden_size
        if self.dense:  # rows: x W_0ᵀ
            return torch.bmm(x.reshape(E, -1, N), matrix_t).view(x.shape)
        if x.ndim == 2:
            return (matrix @ x.reshape(E * N, 1)).view(E, N)
        T = x.shape[1]
        columns = x.transpose(1, 2).reshape(E * N, T)
        return (matrix @ columns).view(E, N, T).transpose(1, 2)


class _Product(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, products):
        ctx.products = products
        return products.times(x)

    @staticmethod
    def backward(ctx, grad):
        return ctx.products.transposed_times(grad), None


class _Recurrence(torch.autograd.Function):
    """One node for the T steps; ``passes`` (:data:`KERNEL` or :data:`LOOP`) run them.
    Either pass pair takes and returns (E, T, N) arrays; the backward one returns
    (δ (E, T, N), the sums (E, 3) of the radius', retention's and leak's gradients,
    ∂L/∂h0 (E, N))."""

    @staticmethod
    def forward(ctx, drive, radius, retention, leak, h0, products, truncation, passes):
        states, squashed = passes.forward(drive, radius, retention, leak, h0, products)
        ctx.save_for_backward(states, squashed, h0, radius, retention, leak)
        ctx.products, ctx.truncation, ctx.passes = products, truncation, passes
        return states

    @staticmethod
    def backward(ctx, grad_states):
        if torch.is_grad_enabled():  # create_graph=True: refused here, where it is asked
            raise RuntimeError(
                "torch_esn.tune's recurrence has first derivatives only: its backward pass "
                "is written out, so create_graph=True (a second derivative) is not supported"
            )
        saved = ctx.saved_tensors
        delta, sums, carry = ctx.passes.backward(ctx.products, ctx.truncation, grad_states, *saved)
        radius = saved[3]
        grad_radius, grad_retention, grad_leak = (c.view_as(radius) for c in sums.unbind(1))
        grad_h0 = carry if ctx.needs_input_grad[4] else None
        return delta, grad_radius, grad_retention, grad_leak, grad_h0, None, None, None


@dataclass(frozen=True)
class Passes:
    """A forward and a backward pass of the recurrence (see :class:`_Recurrence`)."""

    forward: Callable
    backward: Callable


def _kernel_forward(drive, radius, retention, leak, h0, products):
    return native.forward(drive, products.csr, radius, retention, leak, h0)


def _kernel_backward(products, truncation, grad, states, squashed, h0, radius, retention, leak):
    return native.backward(
        products.csr_t, radius, retention, leak, h0, states, squashed, grad, truncation
    )


def _loop_forward(drive, radius, retention, leak, h0, products):
    """Torch's loop, time-major (T, E, N) inside so that each step reads and writes one
    contiguous (E, N) block."""
    E, T, N = drive.shape
    states, squashed = drive.new_empty(T, E, N), drive.new_empty(T, E, N)
    h = h0.contiguous()
    for t in range(T):
        y = torch.tanh(torch.addcmul(drive[:, t], radius, products.times(h)), out=squashed[t])
        h = torch.addcmul(retention * h, leak, y, out=states[t])
    return states.transpose(0, 1), squashed.transpose(0, 1)


def _loop_backward(products, truncation, grad, states, squashed, h0, radius, retention, leak):
    """Torch's loop backwards: the sums over steps accumulated in (E, N) as it goes
    (x_{t−1}·W_0ᵀδ_t for the radius: the product the loop takes anyway), so it allocates
    one (T, E, N) array, δ."""
    grad, states, squashed = (t.transpose(0, 1) for t in (grad, states, squashed))
    T = states.shape[0]
    delta = torch.empty_like(states)  # δ_t = ∂L/∂a_t, time-major
    ones = torch.ones_like(h0)
    sums = h0.new_zeros(3, *h0.shape)  # radius, retention, leak
    carry = torch.zeros_like(h0)  # ∂L/∂x_t from x_{t+1}
    for t in range(T - 1, -1, -1):
        g, y = grad[t] + carry, squashed[t]
        previous = states[t - 1] if t else h0
        d = torch.mul(g, torch.addcmul(ones, y, y, value=-1.0), out=delta[t]).mul_(leak)
        back = products.transposed_times(d)  # W_0ᵀ δ_t
        sums[0].addcmul_(previous, back)
        sums[1].addcmul_(previous, g)
        sums[2].addcmul_(y, g)
        if truncation is not None and t % truncation == 0:
            carry = torch.zeros_like(h0)  # the graph is cut before step t
        else:
            carry = torch.addcmul(retention * g, radius, back)
    return delta.transpose(0, 1), sums.sum(-1).T, carry


KERNEL = Passes(_kernel_forward, _kernel_backward)  # CSR bases, CPU: torch_esn/_native/tuned.c
LOOP = Passes(_loop_forward, _loop_backward)  # anything else


def recurrence(
    drive: torch.Tensor,
    radius: torch.Tensor,
    retention: torch.Tensor,
    leak: torch.Tensor,
    h0: torch.Tensor,
    products: RecurrentProducts,
    truncation: int | None = None,
) -> torch.Tensor:
    """States x(1..T) (E, T, N), contiguous, of the recurrence above for drives (E, T, N),
    coefficients (E, 1) and h0 (E, N), all of the bases' dtype and device; differentiable
    in all five (first derivatives only). ``truncation=k`` stops the gradient through the
    state at every k-th step (t = 0, k, 2k, …: x_{t−1} gets nothing from step t), as
    :func:`~torch_esn.tune.harvest`'s truncated backpropagation through time."""
    E, N = products.instances, products.hidden_size
    basis = products.csr.values if products.csr is not None else products.basis
    steps = drive.shape[1] if drive.ndim == 3 else -1
    for name, t, shape, shown in (
        ("drive", drive, (E, steps, N), f"({E}, T, {N})"),
        ("radius", radius, (E, 1), f"({E}, 1)"),
        ("retention", retention, (E, 1), f"({E}, 1)"),
        ("leak", leak, (E, 1), f"({E}, 1)"),
        ("h0", h0, (E, N), f"({E}, {N})"),
    ):
        if t.shape != shape:
            raise ValueError(f"{name} must be {shown}, got shape {tuple(t.shape)}")
        if t.dtype != basis.dtype or t.device != basis.device:
            raise ValueError(
                f"{name} is {t.dtype} on {t.device}, but the bases are {basis.dtype} on "
                f"{basis.device}"
            )
    if truncation is not None:
        truncation = checks.positive_int("truncation", truncation)
    passes = KERNEL if not products.dense and native.usable(drive, basis) else LOOP
    states = _Recurrence.apply(drive, radius, retention, leak, h0, products, truncation, passes)
    return states.contiguous()
