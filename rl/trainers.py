"""Trainers: B independent trials of one critic on one batched environment, at once.

Every trainer runs the loop of ARCHITECTURE.md: Q for the three actions, ε-greedy choice
(flagged when random), ``critic.commit``, ``env.step``, learning, masked resets of finished
episodes, and goal counting every 1000 steps. Each trial has its own random streams
(:class:`rl.random.StreamRNG`), so trial b of a batched run equals a one-trial run seeded
``seed + b``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import torch

from torch_esn import RidgeStatistics, WindowedStatistics

from .critics import ESNCritic, FNNCritic, TableCritic
from .metrics import EscapeRecorder
from .random import StreamRNG

_STREAM_OFFSET = 1_000_003  # trainer streams are keyed apart from the environment's


@dataclass
class Exploration:
    """ε-greedy exploration. With ``hold > 1`` a random action, once drawn, is held for
    U{1, …, hold} steps (all flagged random): SPEC §3 measures that per-step random actions
    essentially never reach the Mountain Car goal while held ones do (≈ 2.5 EPT for
    hold = 10)."""

    epsilon: Callable[[int], float]
    hold: int = 1


class _Loop:
    def __init__(
        self, env, critic, exploration: Exploration, seed: int, writer=None, log_every: int = 1000
    ) -> None:
        self.env, self.critic, self.exploration = env, critic, exploration
        B = env.num_envs
        self.rng = StreamRNG(B, seed + _STREAM_OFFSET, env.device)
        self.draws = self._exploration_draws()
        self.recorder = EscapeRecorder(B, log_every)
        self.writer, self.log_every = writer, log_every
        self.held = torch.zeros(B, dtype=torch.int64, device=env.device)
        self.held_action = torch.zeros(B, dtype=torch.int64, device=env.device)
        self.episode_steps = torch.zeros(B, dtype=torch.int64, device=env.device)
        self.episode_lengths: list[torch.Tensor] = []

    def _exploration_draws(self, steps: int = 256):
        """Per step: tie-break noise (B, 3), the ε draw (B,), a random action (B,) and a
        hold length (B,), from six uniforms per step and trial, turned into these in blocks
        of ``steps`` steps (one tensor program per block, not per step). ``exploration.hold``
        is read once per block."""
        while True:
            hold = self.exploration.hold
            u = self.rng.uniform(n=6 * steps).view(-1, steps, 6)
            tie_break = 1e-9 * u[..., :3]
            draw = (u[..., 4] * 3).long().clamp(max=2)
            length = 1 + (u[..., 5] * hold).long().clamp(max=hold - 1)
            for i in range(steps):
                yield tie_break[:, i], u[:, i, 3], draw[:, i], length[:, i]

    def choose(self, q: torch.Tensor, step: int) -> tuple[torch.Tensor, torch.Tensor]:
        """ε-greedy action (B,) with random ties among equal Q, and the random flags."""
        eps = self.exploration.epsilon(step)
        tie_break, u_eps, draw, length = next(self.draws)
        greedy = (q + tie_break.to(q)).argmax(-1)  # ties broken at random
        start = (u_eps < eps) & (self.held == 0)
        self.held_action = torch.where(start, draw, self.held_action)
        self.held = torch.where(start, length, self.held)
        random = self.held > 0
        self.held = (self.held - 1).clamp(min=0)
        return torch.where(random, self.held_action, greedy), random

    def env_step(self, step: int, action: torch.Tensor):
        """Step the environment, count goals, reset finished episodes (environment and
        critic). Returns the next observations, rewards, goal flags and episode ends."""
        next_obs, reward, terminated, truncated, _ = self.env.step(action)
        done = terminated | truncated
        self.finish(step, terminated, done)
        if bool(done.any()):
            next_obs = self.env.reset(done)
            self.critic.reset(done, next_obs)
        return next_obs, reward, terminated, done

    def finish(self, step: int, terminated: torch.Tensor, done: torch.Tensor) -> None:
        self.episode_steps += 1
        if bool(done.any()):
            self.episode_lengths.append(self.episode_steps[done].cpu())
            self.episode_steps = torch.where(done, 0, self.episode_steps)
        record = self.recorder.update(terminated)
        if record is not None and self.writer is not None:
            self._log(step + 1, record)

    def _log(self, step: int, record: torch.Tensor) -> None:
        ept = record.double()
        w = self.writer
        w.add_scalar("rollout/escapes_per_1000_steps", float(ept.mean()), step)
        w.add_scalar("rollout/steps_per_goal", float(1000 / ept.mean().clamp(min=1e-9)), step)
        if self.episode_lengths:
            w.add_scalar(
                "rollout/ep_len_mean", float(torch.cat(self.episode_lengths).double().mean()), step
            )
            self.episode_lengths.clear()
        w.add_scalar("train/epsilon", self.exploration.epsilon(step - 1), step)
        w.add_scalar(
            "time/fps",
            self.log_every * self.env.num_envs / max(time.perf_counter() - self._clock, 1e-9),
            step,
        )
        self._clock = time.perf_counter()

    def restart(self) -> torch.Tensor:
        """Re-initialise every trial's episode (a stage repetition, SPEC §3 Schedules)."""
        self.held.zero_()
        self.episode_steps.zero_()
        obs = self.env.reset()
        self.critic.reset(None, obs)
        return obs

    def run(self, steps: int, restarts=(), shaping=None) -> torch.Tensor:
        """Train for ``steps`` steps; returns the EPT records (steps // 1000, B).

        Args:
            restarts: steps at which every trial's episode is re-initialised.
            shaping: ``{attribute: schedule}``: environment attributes set from schedules
                of the step as training goes (goal shaping, ch. 6: e.g. ``goal_steps`` of
                the Modified Mountain Car, ``x_goal`` of the Mountain Car).
        """
        restarts, shaping = set(restarts), dict(shaping or {})
        for name in shaping:
            if not hasattr(self.env, name):
                raise ValueError(f"shaping names {name!r}, which the environment lacks")
        self._clock = time.perf_counter()
        obs = self.restart()
        for step in range(steps):
            for name, schedule in shaping.items():
                value = schedule(step)
                if getattr(self.env, name) != value:
                    setattr(self.env, name, value)
            if step in restarts and step > 0:
                obs = self.restart()
            obs = self.step(step, obs)
        return self.recorder.records

    def step(self, step: int, obs: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError


class SarsaTrainer(_Loop):
    """SARSA (Algorithms 1 and 2): Q(s, a) ← Q + α (r + γ Q(s', a') − Q), the target r
    alone when s' is a goal (an episode cut off at ``max_steps`` is not learned from).
    Each step makes one update: the previous transition's, once a' has been chosen.

    For the lookup table ``rate`` is α (SPEC orientation: α = 0.5, γ = 1). For an
    :class:`~rl.critics.FNNCritic` the per-layer rates live in the critic and ``rate``
    scales them (1.0). For an :class:`~rl.critics.ESNCritic` this is ESN_td: the readout
    follows the TD-error gradient with ``rate`` (thesis: 0.0005, γ = 0.9).
    ``skip_random=True`` leaves random-action steps out of training, as the thesis does
    for its networks.
    """

    def __init__(
        self,
        env,
        critic: TableCritic | FNNCritic | ESNCritic,
        exploration: Exploration,
        *,
        rate: float = 0.5,
        gamma: float = 1.0,
        skip_random: bool = False,
        seed: int = 0,
        writer=None,
    ) -> None:
        super().__init__(env, critic, exploration, seed, writer)
        self.rate, self.gamma, self.skip_random = rate, gamma, skip_random
        self.pending = None  # the last transition, waiting for a'

    def restart(self) -> torch.Tensor:
        self.pending = None
        return super().restart()

    def step(self, step: int, obs: torch.Tensor) -> torch.Tensor:
        critic = self.critic
        q = critic.q_values(obs)
        action, random = self.choose(q, step)
        memory = critic.commit(action)
        if self.pending is not None:  # the previous transition, now that a' is known
            prev_memory, reward, bootstrap, learn = self.pending
            q_next = q.gather(1, action[:, None])[:, 0]
            target = torch.where(bootstrap, reward + self.gamma * q_next, reward)
            error = critic.update(prev_memory, target, self.rate, learn)
            if self.writer is not None and (step + 1) % self.log_every == 0 and bool(learn.any()):
                self.writer.add_scalar("train/td_error", float(error[learn].abs().mean()), step)
        next_obs, reward, terminated, done = self.env_step(step, action)
        # A goal ends the episode (target r alone); a time-out is not learned from.
        learn = terminated | ~done
        if self.skip_random:
            learn = learn & ~random
        self.pending = (memory, reward, ~terminated, learn)
        return next_obs


def finite_horizon_targets(
    rewards: torch.Tensor, dones: torch.Tensor, horizon: int, gamma: float = 1.0
) -> tuple[torch.Tensor, torch.Tensor]:
    r"""Finite-horizon returns :math:`\hat Q(t) = \sum_{k=1}^{h} \gamma^{k-1} r(t+k)`
    that stop at the end of the episode (SPEC §3, Decision).

    Args:
        rewards, dones: (T, B); ``rewards[t]`` and ``dones[t]`` belong to the transition
            that follows the action taken at row t.

    Returns:
        ``(targets, complete)``, (T, B): the returns, and whether each row's horizon is
        fully observed (h rows ahead exist, or the episode ends within them).
    """
    T = rewards.shape[0]
    targets = torch.zeros_like(rewards)
    alive = torch.ones_like(rewards, dtype=torch.bool)  # the episode has not ended yet
    complete = torch.zeros_like(alive)
    discount = 1.0
    for k in range(horizon):
        if k >= T:
            break
        r = torch.zeros_like(rewards)
        r[: T - k] = rewards[k:]
        d = torch.zeros_like(alive)
        d[: T - k] = dones[k:]
        observed = torch.zeros_like(alive)
        observed[: T - k] = True
        targets = targets + torch.where(alive & observed, discount * r, 0.0)
        complete |= alive & observed & d
        alive = alive & ~d
        discount *= gamma
    rows = torch.arange(T, device=rewards.device)[:, None]
    complete |= rows + horizon <= T  # all h rewards observed
    return targets, complete


class _RowBuffer:
    """The rows not yet turned into statistics, preallocated and time-major: features
    (capacity, B, F), rewards, done and random flags (capacity, B), so appending a step
    writes one contiguous block. ``drop`` removes the oldest rows by moving the few that
    remain to the front."""

    def __init__(self, trials: int, capacity: int, features: int, dtype, device) -> None:
        new = dict(device=device)
        self.z = torch.empty(capacity, trials, features, dtype=dtype, **new)
        self.rewards = torch.empty(capacity, trials, dtype=dtype, **new)
        self.dones = torch.empty(capacity, trials, dtype=torch.bool, **new)
        self.random = torch.empty(capacity, trials, dtype=torch.bool, **new)
        self.len = 0

    def append(self, z, reward, done, random) -> None:
        if self.len == self.z.shape[0]:
            raise RuntimeError(f"row buffer full ({self.len} rows): fit before appending")
        t = self.len
        self.z[t] = z
        self.rewards[t] = reward
        self.dones[t] = done
        self.random[t] = random
        self.len += 1

    def rows(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Views of the stored rows: z (T, B, F), rewards, dones, random (T, B)."""
        n = self.len
        return self.z[:n], self.rewards[:n], self.dones[:n], self.random[:n]

    def drop(self, count: int) -> None:
        keep = self.len - count
        for buffer in (self.z, self.rewards, self.dones, self.random):
            buffer[:keep] = buffer[count : self.len].clone()
        self.len = keep


class FiniteHorizonTrainer(_Loop):
    """ESN_lr, Algorithm 3: windowed least squares on finite-horizon returns.

    Each step records the committed features z(t), the reward, the done flag and the random
    flag. Every ``fit_every`` steps the rows whose horizon is now complete are turned into
    one block of sufficient statistics (random-action rows weighted 0) and pushed into a
    sliding :class:`~torch_esn.WindowedStatistics` of ``window`` steps; the readout is
    refitted from the window's total, costing O(F³), not O(window·F²).

    Options beyond the thesis (``benchmarks/mountain_car_ablation.py`` measures each):
    ``fit_random`` keeps random-action rows in the fit (their returns are honest samples
    of the behaviour policy, and the only rows showing non-greedy actions);
    ``standardize`` puts ``ridge`` on standardised features
    (:meth:`torch_esn.RidgeStatistics.solve`).
    """

    def __init__(
        self,
        env,
        critic: ESNCritic,
        exploration: Exploration,
        *,
        horizon: int = 20,
        window: int = 50_000,
        fit_every: int = 1000,
        gamma: float = 1.0,
        ridge: float = 0.0,
        standardize: bool = False,
        fit_random: bool = False,
        seed: int = 0,
        writer=None,
    ) -> None:
        super().__init__(env, critic, exploration, seed, writer)
        self.horizon, self.fit_every, self.gamma, self.ridge = horizon, fit_every, gamma, ridge
        self.standardize, self.fit_random = standardize, fit_random
        self.window = WindowedStatistics(max(1, window // fit_every))
        self.buffer = _RowBuffer(
            env.num_envs,
            fit_every + horizon,
            critic.num_features,
            critic.h.dtype,
            critic.h.device,
        )

    def restart(self) -> torch.Tensor:
        # A stage repetition ends every open horizon: mark the last recorded row done.
        if self.buffer.len:
            self.buffer.dones[self.buffer.len - 1] = True
        return super().restart()

    def step(self, step: int, obs: torch.Tensor) -> torch.Tensor:
        q = self.critic.q_values(obs)
        action, random = self.choose(q, step)
        z = self.critic.commit(action)
        next_obs, reward, _, done = self.env_step(step, action)
        self.buffer.append(z, reward, done, random)
        if (step + 1) % self.fit_every == 0:
            self.fit(step + 1)
        return next_obs

    def fit(self, step: int | None = None) -> None:
        """Turn the rows with complete horizons into a block and refit the readout."""
        z, rewards, dones, random = self.buffer.rows()  # (T, B, ·)
        targets, _ = finite_horizon_targets(rewards, dones, self.horizon, self.gamma)
        # Rows whose h following steps are all observed. (A row whose episode ended sooner
        # is complete earlier, but waiting for the common prefix keeps every trial's
        # blocks, and so its fits, independent of the other trials.)
        ready = max(0, self.buffer.len - self.horizon + 1)
        if ready == 0:
            return
        weight = None if self.fit_random else (~random[:ready]).to(z.dtype).mT
        block = RidgeStatistics.from_data(
            z[:ready].transpose(0, 1),  # (B, ready, F), a view
            targets[:ready].mT.unsqueeze(-1),
            weight,
            instances=z.shape[1],
            bias=self.critic.readout.bias is not None,
        )
        self.window.push(block)
        self.buffer.drop(ready)
        self.critic.readout.fit_statistics(
            self.window.total, ridge=self.ridge, standardize=self.standardize
        )
        if self.writer is not None and step is not None:
            total = self.window.total
            residual = total.residual(self.critic.readout.coefficients().detach())[..., 0]
            per_row = residual / total.count.clamp(min=1)
            self.writer.add_scalar("train/fit_residual", float(per_row.mean()), step)
