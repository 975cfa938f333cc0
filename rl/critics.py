"""Critics: map observations and the three candidate actions to Q values (B, 3), for B
independent trials at once (thesis ch. 4–5, appendix A; SPEC §3, Critics).

Every critic has the same four-call interface, used by the trainers once per step:

- ``q_values(obs)`` → (B, 3): Q for the three candidate actions;
- ``commit(action)`` → the *memory* of the choice (B, …): what :meth:`update` needs to
  move Q(s, a) later — a table index, a network input, an echo-state feature vector;
  recurrent critics also advance their state here;
- ``update(memory, target, rate, mask)`` → TD errors (B,): a step of Q(s, a) towards
  ``target`` on the masked trials (closed-form critics are fitted by their trainer);
- ``reset(mask, obs)``: a new episode for the masked trials, whose first observations
  are ``obs`` (B, M) (recurrent critics may start their memory from it).
"""

from __future__ import annotations

import torch
from torch import nn

from torch_esn import EmbellishedState, Readout, Reservoir

from .envs.base import ACTION_VALUES


def _trial_mask(mask, num_trials: int) -> torch.Tensor:
    """``mask`` if it is a (num_trials,) bool tensor; a clear error otherwise."""
    if (
        not isinstance(mask, torch.Tensor)
        or mask.dtype != torch.bool
        or mask.shape != (num_trials,)
    ):
        got = (
            f"{mask.dtype} of shape {tuple(mask.shape)}"
            if isinstance(mask, torch.Tensor)
            else type(mask).__name__
        )
        raise ValueError(f"mask must be a bool tensor of shape ({num_trials},), got {got}")
    return mask


EPISODE_STARTS = ("zero", "rest")


def _check_episode_start(value) -> str:
    if value not in EPISODE_STARTS:
        raise ValueError(f"episode_start must be one of {list(EPISODE_STARTS)}, got {value!r}")
    return value


def _first_observation(obs, num_trials: int, size: int, like: torch.Tensor) -> torch.Tensor:
    """``obs`` as a (num_trials, size) tensor like ``like``; a clear error otherwise."""
    if not isinstance(obs, torch.Tensor) or obs.shape != (num_trials, size):
        got = tuple(obs.shape) if isinstance(obs, torch.Tensor) else type(obs).__name__
        raise ValueError(
            f'episode_start="rest" needs the first observations: obs of shape '
            f"({num_trials}, {size}), got {got}"
        )
    return obs.to(like)


def _check_rest_grid(grid, observation_size: int) -> tuple[float, float, int]:
    if observation_size != 1:
        raise ValueError(f"rest_grid needs a one-dimensional observation, got {observation_size}")
    try:
        low, high, points = float(grid[0]), float(grid[1]), int(grid[2])
        valid = len(grid) == 3 and low < high and points >= 2
    except (TypeError, ValueError, IndexError):
        valid = False
    if not valid:
        raise ValueError(
            f"rest_grid must be (low, high, points) with low < high and points ≥ 2, got {grid!r}"
        )
    return low, high, points


class TableCritic(nn.Module):
    """Lookup table over (x, ẋ, a) with one table per trial, Q₀ = 0 (optimistic: every
    step costs −1).

    The grid of SPEC §3: x ∈ [−1.2, 0.5] in steps of 0.1 (18 points) and ẋ ∈ [−2.7, 2.7]
    in steps of 0.1 (55 points), 2970 entries; a state is looked up at its nearest grid
    point (values outside the grid clamp to its edge). Observations are the full state
    (x, ẋ), (B, 2).
    """

    def __init__(
        self,
        num_trials: int,
        *,
        x_range: tuple[float, float] = (-1.2, 0.5),
        v_range: tuple[float, float] = (-2.7, 2.7),
        step: float = 0.1,
        initial_value: float = 0.0,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        super().__init__()
        self.x_low, self.v_low, self.step = x_range[0], v_range[0], step
        self.x_bins = round((x_range[1] - x_range[0]) / step) + 1
        self.v_bins = round((v_range[1] - v_range[0]) / step) + 1
        self.initial_value = initial_value
        table = torch.full((num_trials, self.x_bins, self.v_bins, 3), initial_value, dtype=dtype)
        self.register_buffer("table", table)

    def cells(self, obs: torch.Tensor) -> torch.Tensor:
        """Flat (x, ẋ) cell index per trial, (B,) int64."""
        i = torch.round((obs[:, 0] - self.x_low) / self.step).long().clamp(0, self.x_bins - 1)
        j = torch.round((obs[:, 1] - self.v_low) / self.step).long().clamp(0, self.v_bins - 1)
        return i * self.v_bins + j

    def q_values(self, obs: torch.Tensor) -> torch.Tensor:
        rows = torch.arange(len(obs), device=obs.device)
        self._cells = self.cells(obs)
        return self.table.view(len(obs), -1, 3)[rows, self._cells]

    def commit(self, action: torch.Tensor) -> torch.Tensor:
        """The flat table index of (s, a) per trial, (B,) int64."""
        return self._cells * 3 + action

    def reset(self, mask: torch.Tensor | None = None, obs: torch.Tensor | None = None) -> None:
        """Stateless between episodes."""

    @torch.no_grad()
    def update(self, memory, target, rate: float, mask=None) -> torch.Tensor:
        """Q(s, a) ← Q(s, a) + rate (target − Q(s, a)) on the masked trials, for the
        entries ``memory`` returned by :meth:`commit`; returns the TD errors."""
        B = len(memory)
        flat = self.table.view(B, -1)
        rows = torch.arange(B, device=memory.device)
        error = target - flat[rows, memory]
        step = rate * error if mask is None else torch.where(mask, rate * error, 0.0)
        flat[rows, memory] += step
        return error


class ESNCritic(nn.Module):
    """An echo state network per trial, Q read out of the tentative next echo state.

    Input u(t) = (x, a, b): the observed position, the candidate action and the bias
    b = 0.2; features z = [u, x, u², x²], 2(M + N) = 206 for N = 100 (SPEC §1). Q for each
    candidate action is the readout of the reservoir state that action would produce;
    :meth:`commit` keeps the chosen one (Algorithm 3). Trial b uses reservoir instance b
    (seed ``seed + b``). Defaults are the thesis's ch. 5.1.3: N = 100, density 0.04 with
    ±1 weights, spectral radius α = 0.9, W_in density 0.5 on U[−0.14, 0.14]; the update
    is plain tanh (``leak_rate`` 1) unless ``leak_rate`` or the thesis's leaky-integrator
    constants (``time_constant=0.44, leak=0.9, dt=0.1`` in ch. 5.1.3) are given.

    ``episode_start`` is where the echo state starts an episode: ``"zero"`` (the thesis,
    ch. 5.1.5) or ``"rest"``, the reservoir's rest state under the first observation with
    action 0 held forever (:meth:`torch_esn.Reservoir.rest_state`, ``rest_iterations``
    refinement steps). Mountain Car starts at rest (ẋ₀ = 0); from the zero state the first
    steps see the input jump from 0 to x₀, which a reservoir reads as a velocity ∝ x₀.
    ``rest_grid=(low, high, points)`` (one-dimensional observations) tabulates every
    trial's rest state once at ``points`` evenly spaced first observations and interpolates
    linearly at each reset, instead of a fixed-point solve per reset (observations outside
    [low, high] are solved exactly); the table is rebuilt if the reservoir changes.
    """

    def __init__(
        self,
        num_trials: int,
        hidden_size: int = 100,
        *,
        observation_size: int = 1,
        density: float = 0.04,
        spectral_radius: float = 0.9,
        distribution: str = "binary",
        input_scale: float = 0.14,
        input_density: float = 0.5,
        bias: float = 0.2,
        leak_rate: float | None = None,
        time_constant: float | None = None,
        dt: float | None = None,
        leak: float = 1.0,
        squares: bool = True,
        episode_start: str = "zero",
        rest_iterations: int = 30,
        rest_grid: tuple[float, float, int] | None = None,
        seed: int | None = None,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__()
        self.episode_start = _check_episode_start(episode_start)
        if (
            isinstance(rest_iterations, bool)
            or not isinstance(rest_iterations, int)
            or rest_iterations < 0
        ):
            raise ValueError(f"rest_iterations must be a non-negative int, got {rest_iterations!r}")
        self.rest_iterations = rest_iterations
        self.rest_grid = (
            None if rest_grid is None else _check_rest_grid(rest_grid, observation_size)
        )
        self._rest_table: tuple[tuple, tuple[torch.Tensor, torch.Tensor]] | None = None
        self.reservoir = Reservoir(
            observation_size + 1,
            hidden_size,
            spectral_radius=spectral_radius,
            density=density,
            distribution=distribution,
            input_scale=input_scale,
            input_density=input_density,
            input_bias=bias,
            leak_rate=1.0 if leak_rate is None and time_constant is None else leak_rate,
            time_constant=time_constant,
            dt=dt,
            leak=leak,
            instances=num_trials,
            seed=seed,
            dtype=dtype,
            device=device,
        )
        self.features = EmbellishedState(squares=squares)
        inputs = observation_size + 2  # (observation, action, bias)
        self.readout = Readout(
            self.features.num_features(inputs, hidden_size),
            1,
            instances=num_trials,
            dtype=dtype,
            device=device,
        )
        self.bias = bias
        self.register_buffer("h", torch.zeros(num_trials, hidden_size, dtype=dtype, device=device))
        self.register_buffer("actions", torch.tensor(ACTION_VALUES, dtype=dtype, device=device))
        # the (a, b) columns of the three candidate inputs u = (x, a, b)
        action_bias = torch.stack([self.actions, torch.full_like(self.actions, bias)], -1)
        self.register_buffer("action_bias", action_bias.unsqueeze(0), persistent=False)
        self._features: torch.Tensor | None = None
        # z = [u, x, u², x²] (or [u, x]): where the echo state x sits in z
        self._state_columns = slice(inputs, inputs + hidden_size)

    @property
    def num_features(self) -> int:
        return self.readout.in_features

    def candidate_features(self, obs: torch.Tensor) -> torch.Tensor:
        """Tentative next states for the three actions and their features (B, 3, F)."""
        B = self.h.shape[0]
        state = obs.unsqueeze(1).expand(B, 3, obs.shape[-1])
        u = torch.cat([state, self.action_bias.expand(B, 3, 2)], -1)  # (B, 3, M + 1)
        tentative = self.reservoir.candidate_steps(u[..., :-1], self.h)  # (B, 3, N)
        self._features = self.features(u, tentative)
        return self._features

    @torch.no_grad()
    def q_values(self, obs: torch.Tensor) -> torch.Tensor:
        return self._q(self.candidate_features(obs))

    def _q(self, z: torch.Tensor) -> torch.Tensor:
        """Q of features z (B, C, F) → (B, C), trial b read by readout b (no checks: the
        critic built z itself)."""
        readout = self.readout
        if readout.bias is None:
            return torch.bmm(z, readout.weight.mT)[..., 0]
        return torch.baddbmm(readout.bias.unsqueeze(1), z, readout.weight.mT)[..., 0]

    def commit(self, action: torch.Tensor) -> torch.Tensor:
        """Keep the tentative state of the chosen actions; returns their features z (B, F),
        the memory of the choice: Q(s, a) = readout(z)."""
        if self._features is None:
            raise RuntimeError("call q_values before commit")
        rows = torch.arange(len(action), device=action.device)
        chosen = self._features[rows, action]
        self.h.copy_(chosen[:, self._state_columns])
        self._features = None
        return chosen

    def reset(self, mask: torch.Tensor | None = None, obs: torch.Tensor | None = None) -> None:
        """A new episode for the masked trials (all when ``mask`` is None): their echo
        state is zeroed (ch. 5.1.5) or, with ``episode_start="rest"``, set to the rest
        state under their first observation ``obs`` (B, M) and action 0."""
        B = len(self.h)
        mask = None if mask is None else _trial_mask(mask, B)
        if self.episode_start == "zero":
            if mask is None:
                self.h.zero_()
            else:
                self.h.masked_fill_(mask.unsqueeze(-1), 0.0)
            return
        obs = _first_observation(obs, B, self.reservoir.input_size - 1, self.h)
        mask = torch.ones(B, dtype=torch.bool, device=self.h.device) if mask is None else mask
        if self.rest_grid is not None:
            rest, outside = self._tabulated_rest_state(obs)
            self.h.copy_(torch.where(mask.unsqueeze(-1), rest, self.h))
            mask = mask & outside  # left for the exact solve
            if not bool(mask.any()):
                return
        trials = mask.nonzero()[:, 0]
        first = obs[trials]
        u = torch.cat([first, torch.zeros_like(first[:, :1])], -1)  # (x, a = 0)
        self.h[trials] = self.reservoir.rest_state(
            u, instances=trials, iterations=self.rest_iterations
        )

    def _tabulated_rest_state(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Every trial's rest state under ``obs`` (B, 1), interpolated linearly in the table
        of ``rest_grid``, (B, N); and which observations lie outside the grid (B,)."""
        low, high, points = self.rest_grid
        base, segments = self._rest_state_segments()
        position = obs[:, 0].sub(low).mul_((points - 1) / (high - low))
        clamped = position.clamp(0, points - 1)
        left = clamped.floor().clamp_(max=points - 2)
        start_and_slope = segments.index_select(0, left.long().add_(base))  # (B, 2, N)
        offset = (clamped - left).unsqueeze(-1)
        rest = torch.addcmul(start_and_slope[:, 0], start_and_slope[:, 1], offset)
        return rest, clamped != position

    def _rest_state_segments(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(base, segments)``: the table of ``rest_grid`` as segments, (B·(points − 1),
        2, N), whose row base[b] + g holds trial b's rest state at grid point g and the step
        to point g + 1; base (B,) = b·(points − 1). Built on first use and again whenever
        the reservoir's weights or the settings change."""
        key = (
            self.rest_grid,
            self.rest_iterations,
            *((t.data_ptr(), t._version) for t in self.reservoir.buffers()),
        )
        if self._rest_table is None or self._rest_table[0] != key:
            low, high, points = self.rest_grid
            B, N = self.h.shape
            grid = torch.linspace(low, high, points, dtype=self.h.dtype, device=self.h.device)
            u = torch.stack([grid, torch.zeros_like(grid)], -1).repeat(B, 1)
            with torch.no_grad():  # rows instance-major: row b·points + g is trial b
                table = self.reservoir.rest_state(u, iterations=self.rest_iterations)
            table = table.view(B, points, N)
            segments = torch.stack([table[:, :-1], table.diff(dim=1)], 2).view(-1, 2, N)
            base = torch.arange(B, device=self.h.device) * (points - 1)
            self._rest_table = key, (base, segments)
        return self._rest_table[1]

    @torch.no_grad()
    def update(self, memory, target, rate: float, mask=None) -> torch.Tensor:
        """ESN_td: one TD-error gradient step of the readout on the masked trials,
        W ← W + rate (target − Q) z, c ← c + rate (target − Q), for the features z
        (``memory``, (B, F)) of the chosen actions; returns the TD errors (B,)."""
        readout = self.readout
        error = target - self._q(memory.unsqueeze(1))[:, 0]
        step = rate * (error if mask is None else torch.where(mask, error, 0.0))
        readout.weight += (step.unsqueeze(-1) * memory).unsqueeze(1)  # (B, 1, F)
        if readout.bias is not None:
            readout.bias += step.unsqueeze(-1)
        return error


class FNNCritic(nn.Module):
    """A feed-forward Q network per trial: one tanh hidden layer and a linear output,
    input (observation…, a), weights U[−0.1, 0.1] (thesis ch. 4, Algorithm 2).

    ``frames=2`` with a position-only environment feeds (x_t, x_{t−1}, a): the two-frame
    baseline for the second-order-Markov Mountain Car (SPEC §3, Issue: a fair
    non-Markovian baseline). At an episode's start the previous frame is zero
    (``episode_start="zero"``) or the first observation itself (``"rest"``: the system
    was at rest, as Mountain Car's ẋ₀ = 0, so x_t − x_{t−1} reads 0 and not x₀).

    :meth:`update` is a TD step on the masked trials, by hand-written backpropagation with
    per-layer learning rates (0.05 hidden, 0.001 output in the thesis); the memory of a
    choice is the network input (B, I). Trial b's weights are drawn from seed ``seed + b``.
    """

    def __init__(
        self,
        num_trials: int,
        hidden_size: int = 25,
        *,
        observation_size: int = 2,
        frames: int = 1,
        hidden_rate: float = 0.05,
        output_rate: float = 0.001,
        init_scale: float = 0.1,
        episode_start: str = "zero",
        seed: int = 0,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        super().__init__()
        self.episode_start = _check_episode_start(episode_start)
        if frames not in (1, 2):
            raise ValueError(f"frames must be 1 or 2, got {frames!r}")
        self.frames, self.observation_size = frames, observation_size
        self.hidden_rate, self.output_rate = hidden_rate, output_rate
        inputs = observation_size * frames + 1
        draws = []
        for b in range(num_trials):  # once, at construction: one generator per trial seed
            g = torch.Generator().manual_seed(seed + b)
            size = inputs * hidden_size + 2 * hidden_size + 1
            draws.append((torch.rand(size, generator=g, dtype=torch.float64) * 2 - 1) * init_scale)
        flat = torch.stack(draws).to(dtype)
        n1 = inputs * hidden_size
        self.register_buffer("w1", flat[:, :n1].reshape(num_trials, inputs, hidden_size).clone())
        self.register_buffer("b1", flat[:, n1 : n1 + hidden_size].clone())
        self.register_buffer("w2", flat[:, n1 + hidden_size : n1 + 2 * hidden_size].clone())
        self.register_buffer("b2", flat[:, -1].clone())
        self.register_buffer("previous", torch.zeros(num_trials, observation_size, dtype=dtype))
        self.register_buffer("actions", torch.tensor(ACTION_VALUES, dtype=dtype))

    def inputs(self, obs: torch.Tensor, action_values: torch.Tensor) -> torch.Tensor:
        """Network inputs for observations (B, M) and action values (B, C) → (B, C, I)."""
        frames = [obs] if self.frames == 1 else [obs, self.previous]
        state = torch.cat(frames, -1).unsqueeze(1).expand(-1, action_values.shape[1], -1)
        return torch.cat([state, action_values.unsqueeze(-1)], -1)

    def _forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Hidden activations (B, C, H) and Q (B, C) for inputs x (B, C, I)."""
        hidden = torch.baddbmm(self.b1.unsqueeze(1), x, self.w1).tanh_()
        q = torch.baddbmm(self.b2[:, None, None], hidden, self.w2.unsqueeze(-1))
        return hidden, q[..., 0]

    @torch.no_grad()
    def q_values(self, obs: torch.Tensor) -> torch.Tensor:
        self._candidates = self.inputs(obs, self.actions.expand(len(obs), 3))  # (B, 3, I)
        self._obs = obs
        return self._forward(self._candidates)[1]

    def commit(self, action: torch.Tensor) -> torch.Tensor:
        """The network input of the chosen actions (B, I); the observation acted on
        becomes the previous frame."""
        rows = torch.arange(len(action), device=action.device)
        chosen = self._candidates[rows, action]
        if self.frames == 2:
            self.previous.copy_(self._obs)
        return chosen

    def reset(self, mask: torch.Tensor | None = None, obs: torch.Tensor | None = None) -> None:
        """A new episode for the masked trials (all when ``mask`` is None): the previous
        frame becomes zero, or the first observation ``obs`` with ``episode_start="rest"``."""
        B = len(self.previous)
        mask = (
            torch.ones(B, dtype=torch.bool, device=self.previous.device)
            if mask is None
            else _trial_mask(mask, B)
        )
        if self.episode_start == "zero":
            self.previous.masked_fill_(mask.unsqueeze(-1), 0.0)
        else:
            obs = _first_observation(obs, B, self.observation_size, self.previous)
            self.previous.copy_(torch.where(mask.unsqueeze(-1), obs, self.previous))

    @torch.no_grad()
    def update(self, memory, target, rate: float = 1.0, mask=None) -> torch.Tensor:
        """One TD step towards ``target`` for the inputs ``memory`` (B, I) on the masked
        trials; returns the TD errors. ``rate`` scales both layer rates."""
        x = memory
        hidden, q = self._forward(x.unsqueeze(1))
        hidden, q = hidden[:, 0], q[:, 0]
        error = target - q
        step = error if mask is None else torch.where(mask, error, 0.0)
        # back through tanh: δ = step · w2 · (1 − hidden²), (B, H)
        delta = (step.unsqueeze(-1) * self.w2).mul_(1 - hidden.square())
        output_rate, hidden_rate = rate * self.output_rate, rate * self.hidden_rate
        self.w2.addcmul_(step.unsqueeze(-1), hidden, value=output_rate)
        self.b2.add_(step, alpha=output_rate)
        self.w1.baddbmm_(x.unsqueeze(-1), delta.unsqueeze(1), alpha=hidden_rate)  # x δᵀ
        self.b1.add_(delta, alpha=hidden_rate)
        return error
