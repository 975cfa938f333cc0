"""Reservoir memory for any learner: an echo state driven by the observations (and the
previous action) of B environments, advanced once per step, reset per element."""

from __future__ import annotations

import numbers
import warnings

import numpy as np
import torch
from torch import nn

from torch_esn import Reservoir, checks

from ..critics._common import EPISODE_STARTS

# Settings that work out of the box on the Gymnasium control tasks without velocities
# (CartPole, Pendulum, MountainCarContinuous, Acrobot): every other one is Reservoir's.
MEMORY_RESERVOIR = dict(
    spectral_radius=0.9, density=0.1, distribution="uniform", input_scale=1.0, leak_rate=0.5
)


class EchoStateMemory(nn.Module):
    r"""An echo state per environment, the memory an RL learner reads beside its
    observation (no backpropagation through time: the reservoir is fixed).

    .. math::

        u(t) &= \big[(o(t) - c) \oslash s,\; e(a(t-1))\big] \\
        x(t) &= (1 - a\lambda)\,x(t-1) + \lambda \tanh\big(W_{ih}[u(t), b] + W_{hh}\,x(t-1)\big)

    with the observation o(t) centred and scaled by c and s (the centre and half-width of
    its bounds where they are finite: the inputs then lie in [−1, 1]), e(a) the previous
    action's encoding (zero at an episode's first step) and the update of
    :class:`torch_esn.Reservoir` (one instance: every environment has the same reservoir,
    so copies of an environment in a vector env agree). An episode starts from x = 0
    (``episode_start="zero"``), so x(0) has seen o(0) once, or from the reservoir's rest
    state under (o(0), 0) held (``"rest"``: :meth:`torch_esn.Reservoir.rest_state`).

    Shapes: observations (B, M), encoded actions (B, A), states (B, N).

    Args:
        observation_size: M. hidden_size: N.
        action_size: A, the size of the previous action's encoding (0: not fed).
        center, scale: c and s, (M,) each (default 0 and 1).
        input_bias: b, the constant input (None: none).
        episode_start: ``"zero"`` or ``"rest"`` (above).
        seed: the reservoir's draw.
        dtype, device: of the reservoir and the states (default float32, CPU).
        reservoir: the reservoir's other settings, passed to :class:`torch_esn.Reservoir`;
            unset ones are :data:`MEMORY_RESERVOIR` (spectral radius 0.9, density 0.1,
            uniform weights, input scale 1, leak rate 0.5).
    """

    def __init__(
        self,
        observation_size: int,
        hidden_size: int = 100,
        *,
        action_size: int = 0,
        center: torch.Tensor | None = None,
        scale: torch.Tensor | None = None,
        input_bias: float | None = 0.2,
        episode_start: str = "zero",
        seed: int = 0,
        dtype: torch.dtype = torch.float32,
        device: torch.device | str | None = None,
        **reservoir,
    ) -> None:
        super().__init__()
        self.observation_size = checks.positive_int("observation_size", observation_size)
        self.action_size = checks.non_negative_int("action_size", action_size)
        self.episode_start = checks.choice("episode_start", episode_start, EPISODE_STARTS)
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
            raise ValueError(f"seed must be an int, got {seed!r}")
        for name in ("instances", "feedback_size", "input_size", "hidden_size"):
            if name in reservoir:
                raise TypeError(f"EchoStateMemory sets the reservoir's {name} itself")
        self.reservoir = Reservoir(
            self.observation_size + self.action_size,
            hidden_size,
            **{**MEMORY_RESERVOIR, **reservoir},
            input_bias=input_bias,
            seed=int(seed),
            dtype=dtype,
            device=device,
        )
        self.hidden_size = self.reservoir.hidden_size
        like = self.reservoir.recurrent_basis
        center = like.new_zeros(observation_size) if center is None else center
        scale = like.new_ones(observation_size) if scale is None else scale
        center = torch.as_tensor(center, dtype=like.dtype, device=like.device)
        scale = torch.as_tensor(scale, dtype=like.dtype, device=like.device)
        center = checks.tensor("center", center, ndim=1, last=observation_size)
        scale = checks.tensor("scale", scale, ndim=1, last=observation_size)
        if not bool((scale > 0).all()):
            raise ValueError(f"scale must be positive, got {checks.short(scale)}")
        self.register_buffer("center", center.clone())
        self.register_buffer("scale", scale.clone())

    @property
    def dtype(self) -> torch.dtype:
        return self.reservoir.dtype

    @property
    def device(self) -> torch.device:
        return self.reservoir.device

    @property
    def state_bound(self) -> float:
        """Every state entry stays within ±bound from a start inside it: 1 for a
        retention 1 − aλ ≥ 0 of tanh units (the leaky update is a convex combination of x
        and tanh(·) when a = 1; with a ≠ 1 the bound is 1/a)."""
        return max(1.0, 1.0 / float(self.reservoir.decay.min()))

    def inputs(self, obs: torch.Tensor, previous_action: torch.Tensor | None) -> torch.Tensor:
        """u = [(o − c)/s, e(a)], (B, M + A); a zero action where ``previous_action`` is
        None."""
        u = (obs.to(self.center) - self.center) / self.scale
        if not self.action_size:
            return u
        if previous_action is None:
            previous_action = u.new_zeros(u.shape[0], self.action_size)
        return torch.cat([u, previous_action.to(u)], -1)

    @torch.no_grad()
    def start(self, obs: torch.Tensor) -> torch.Tensor:
        """The echo state x(0) of episodes whose first observations are ``obs`` (B, M)."""
        obs = self._check_obs(obs)
        u = self.inputs(obs, None)
        if self.episode_start == "rest":
            return self.reservoir.rest_state(u)
        h = u.new_zeros(u.shape[0], self.hidden_size)
        return self.reservoir.step(u, h, check=False)

    @torch.no_grad()
    def forward(
        self, obs: torch.Tensor, h: torch.Tensor, previous_action: torch.Tensor | None = None
    ) -> torch.Tensor:
        """x(t) from x(t−1) = ``h`` (B, N), o(t) = ``obs`` (B, M) and the encoded a(t−1)
        (B, A)."""
        obs = self._check_obs(obs)
        h = checks.tensor("h", h, ndim=2, last=self.hidden_size, like=self.center)
        if h.shape[0] != obs.shape[0]:
            raise ValueError(f"h has {h.shape[0]} rows but obs has {obs.shape[0]}")
        if previous_action is not None:
            previous_action = checks.tensor(
                "previous_action", previous_action, ndim=2, last=self.action_size, like=h
            )
        return self.reservoir.step(self.inputs(obs, previous_action), h, check=False)

    def _check_obs(self, obs: torch.Tensor) -> torch.Tensor:
        return checks.tensor("obs", obs, ndim=2, last=self.observation_size)

    @torch.no_grad()
    def arrays(self) -> ArrayEchoState:
        """The same update on NumPy arrays (a copy of the weights as they are now), for
        learners whose observations are arrays (Gymnasium's wrappers): one environment's
        step is then a 10 µs matrix–vector product, where a call into torch costs ~80 µs."""
        return ArrayEchoState(self)


# the rest start's solve: Reservoir.rest_state's defaults
REST_ITERATIONS, REST_TOLERANCE, REST_MAX_ITERATIONS = 30, 1e-6, 10_000


class ArrayEchoState:
    """:class:`EchoStateMemory`'s update on NumPy arrays of its dtype, dense:
    x ← r x + λ tanh(u W_inᵀ + b w_b + x W_hhᵀ), rows of (B, ·) arrays; the rest start is
    :func:`torch_esn.rest.rest_state`'s solve (the clipped linearised fixed point, then
    :data:`REST_ITERATIONS` steps and more until a step moves a row by at most
    :data:`REST_TOLERANCE`) in NumPy: an episode start then costs ~1 ms, not torch's ~3."""

    def __init__(self, memory: EchoStateMemory) -> None:
        reservoir = memory.reservoir
        M = reservoir.input_size
        w_in = reservoir.weight_ih[0].cpu()  # (N, M [+ 1])
        self.memory = memory
        self.w_in_t = w_in[:, :M].mT.contiguous().numpy()
        bias = reservoir.input_bias
        drive = w_in[:, M] * bias[0] if bias is not None else torch.zeros(w_in.shape[0])
        self.drive = drive.to(w_in.dtype).numpy()
        self.w_hh_t = reservoir.weight_hh[0].cpu().mT.contiguous().numpy()
        self.retention = float(reservoir.retention[0])
        self.rate = float(reservoir.leak_rate[0])
        self.center = memory.center.cpu().numpy()
        self.scale = memory.scale.cpu().numpy()
        self.dtype = self.w_hh_t.dtype
        self.action_size = memory.action_size
        if memory.episode_start == "rest":
            operator = reservoir.operator(live=False)
            self.linear_rest_t = operator.linear_rest()[0].cpu().mT.contiguous().numpy()
            self.bound = self.dtype.type(1.0 / float(reservoir.decay[0]))

    def inputs(self, obs: np.ndarray, previous_action: np.ndarray | None) -> np.ndarray:
        u = (np.asarray(obs, dtype=self.dtype) - self.center) / self.scale
        if not self.action_size:
            return u
        if previous_action is None:
            previous_action = np.zeros((u.shape[0], self.action_size), dtype=self.dtype)
        return np.concatenate([u, previous_action.astype(self.dtype, copy=False)], -1)

    def step(self, obs: np.ndarray, h: np.ndarray, previous_action=None) -> np.ndarray:
        """x(t) (B, N) from h (B, N), obs (B, M) and the encoded previous actions (B, A)."""
        z = self.inputs(obs, previous_action) @ self.w_in_t
        z += self.drive
        z += h @ self.w_hh_t
        np.tanh(z, out=z)
        if self.retention == 0.0:
            return z if self.rate == 1.0 else z * self.dtype.type(self.rate)
        return self.dtype.type(self.retention) * h + self.dtype.type(self.rate) * z

    def start(self, obs: np.ndarray) -> np.ndarray:
        """x(0) (B, N) of episodes whose first observations are ``obs`` (B, M)."""
        obs = np.asarray(obs, dtype=self.dtype)
        if self.memory.episode_start == "rest":
            return self._rest(obs)
        return self.step(obs, np.zeros((obs.shape[0], len(self.drive)), dtype=self.dtype))

    def _rest(self, obs: np.ndarray) -> np.ndarray:
        """The fixed points x* = r x* + λ tanh(d + x* W_hhᵀ) under d = u W_inᵀ + b w_b."""
        drive = self.inputs(obs, None) @ self.w_in_t + self.drive
        x = drive @ self.linear_rest_t  # the linearised fixed point, (aI − W)⁻¹ d
        x = np.clip(np.where(np.isfinite(x), x, 0), -self.bound, self.bound)
        retention, rate = self.dtype.type(self.retention), self.dtype.type(self.rate)

        def update(x):
            return retention * x + rate * np.tanh(drive + x @ self.w_hh_t)

        for _ in range(REST_ITERATIONS):
            x = update(x)
        moving = np.ones((x.shape[0], 1), bool)
        for _ in range(REST_MAX_ITERATIONS - REST_ITERATIONS):
            new = update(x)
            moving &= np.abs(new - x).max(-1, keepdims=True) > REST_TOLERANCE
            x = np.where(moving, new, x)
            if not moving.any():
                return x
        warnings.warn(
            f"the rest start: {int(moving.sum())} of {len(x)} states still move by more than "
            f"{REST_TOLERANCE} after {REST_MAX_ITERATIONS} steps (the update is barely "
            "contracting: spectral radius near the decay); they are the last iterates",
            RuntimeWarning,
            stacklevel=3,
        )
        return x

    def restart(self, h: np.ndarray, mask: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """``h`` with the rows of ``mask`` (B,) restarted from their observations ``obs``."""
        if not mask.any():
            return h
        h = h.copy()
        h[mask] = self.start(obs[mask])
        return h
