"""The training loop every trainer shares: choose, commit, step, reset, count goals, log."""

from __future__ import annotations

import copy
import numbers
import os
import time
from collections.abc import Sequence
from pathlib import Path

import torch

from torch_esn.threads import threads

from ..critics.protocol import Critic, require
from ..metrics import EpisodeRecorder, EscapeRecorder
from ..streams import StreamRNG
from .exploration import Exploration, ExplorationDraws
from .selection import ReadoutSelection

_STREAM_OFFSET = 1_000_003  # trainer streams are keyed apart from the environment's


class TrainingLoop:
    """B independent trials of one critic on one batched environment, at once.

    Each step: Q for the candidate actions, an ε-greedy choice (flagged when random),
    ``critic.commit``, ``env.step``, learning (:meth:`step`, per trainer), masked resets of
    finished episodes, and goal counting every ``log_every`` steps. Each trial has its own
    random streams (:class:`rl.streams.StreamRNG`), so trial b of a batched run equals a
    one-trial run seeded ``seed + b``; ``seed`` may also be B ints, trial b's streams then
    those of a one-trial run seeded ``seed[b]`` (several trials may share one, e.g. to run
    one exploration stream on several reservoirs).

    The per-step loop runs on ``step_threads`` torch threads (default 1): its tensors are
    small, and extra threads only wait on each other — by an order of magnitude when another
    process occupies a core (:mod:`torch_esn.threads`). Trainers run their periodic large
    operations (readout fits) with the thread count torch had when :meth:`run` was called.

    TensorBoard tags (aggregated over trials; Stable-Baselines3's where it has them):
    ``rollout/escapes_per_1000_steps``, ``rollout/steps_per_goal``, ``rollout/ep_len_mean``,
    ``rollout/ep_rew_mean``, ``train/epsilon``, ``time/fps``, and each trainer's own.
    """

    # the readout selection of a trainer that judges its refits (WindowedFitTrainer), or None
    selection: ReadoutSelection | None = None

    def __init__(
        self,
        env,
        critic,
        exploration: Exploration,
        seed: int | Sequence[int],
        writer=None,
        log_every: int = 1000,
        step_threads: int | None = 1,
    ) -> None:
        if not isinstance(exploration, Exploration):
            raise TypeError(f"exploration must be an Exploration, got {exploration!r}")
        require(critic, Critic, type(self).__name__)
        num_actions = critic.num_actions
        if num_actions != env.num_actions:
            raise ValueError(
                f"the critic scores {num_actions} actions but the environment has {env.num_actions}"
            )
        self.env, self.critic, self.exploration = env, critic, exploration
        B = env.num_envs
        if isinstance(seed, numbers.Integral):  # numpy's integers too
            keys = int(seed) + _STREAM_OFFSET
        else:
            keys = [int(s) + _STREAM_OFFSET for s in seed]
            if len(keys) != B:
                raise ValueError(f"seed must be an int or {B} ints (one per trial), got {seed!r}")
        self.rng = StreamRNG(B, keys, env.device)
        self.draws = ExplorationDraws(self.rng, num_actions, exploration)
        self.recorder = EscapeRecorder(B, log_every)
        self.writer, self.log_every = writer, log_every
        self.held = torch.zeros(B, dtype=torch.int64, device=env.device)
        self.held_action = torch.zeros(B, dtype=torch.int64, device=env.device)
        self.episode_steps = torch.zeros(B, dtype=torch.int64, device=env.device)
        self.episode_lengths: list[torch.Tensor] = []
        self.episode_return = torch.zeros(B, dtype=torch.float64, device=env.device)
        self.episode_returns: list[torch.Tensor] = []  # ended episodes' returns, till logged
        # per trial, the fewest steps an episode took to reach the goal (0: none yet);
        # zero it to measure from a later step on
        self.shortest_goal_episode = torch.zeros(B, dtype=torch.int64, device=env.device)
        # every ended episode's length and outcome, once :meth:`record_episodes` is called
        self.episodes: EpisodeRecorder | None = None
        self.step_count = 0  # steps trained so far: a resumed run continues from here
        self.step_threads = step_threads
        self.large_threads: int | None = None  # torch's thread count outside the step loop
        self.callbacks: list = []  # add_callback's; not part of the state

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
        self.episode_return += reward
        self.finish(step, terminated, done)
        if bool(done.any()):
            next_obs = self.env.reset(done)
            self.critic.reset(done, next_obs)
        return next_obs, reward, terminated, done

    def finish(self, step: int, terminated: torch.Tensor, done: torch.Tensor) -> None:
        self.episode_steps += 1
        if bool(terminated.any()):
            best = self.shortest_goal_episode
            shorter = terminated & ((best == 0) | (self.episode_steps < best))
            self.shortest_goal_episode = torch.where(shorter, self.episode_steps, best)
        if bool(done.any()):
            if self.episodes is not None:
                self.episodes.update(done, terminated, self.episode_steps)
            self._episodes_ended(done, terminated, self.episode_steps)
            if self.writer is not None:  # kept for the next log line only
                self.episode_lengths.append(self.episode_steps[done].cpu())
                self.episode_returns.append(self.episode_return[done].cpu())
            self.episode_steps = torch.where(done, 0, self.episode_steps)
            self.episode_return = torch.where(done, 0.0, self.episode_return)
        record = self.recorder.update(terminated)
        if record is not None:
            if self.writer is not None:
                self._log(step + 1, record)
            for callback in self.callbacks:
                callback(step + 1, record)

    def add_callback(self, callback) -> None:
        """Call ``callback(step, record)`` every ``log_every`` steps while training: the
        steps trained so far and each trial's goals over the last ``log_every`` steps,
        (B,) int64 (e.g. a progress bar; it must not change the trainer)."""
        self.callbacks.append(callback)

    def _episodes_ended(
        self, done: torch.Tensor, goal: torch.Tensor, lengths: torch.Tensor
    ) -> None:
        """Called when episodes end (``done`` (B,)), before their counters restart; a
        trainer that judges its policies by their episodes overrides it."""

    def _shaping_changed(self) -> None:
        """Called when a shaping schedule changes the environment (the goal moved)."""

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
        if self.episode_returns:
            w.add_scalar("rollout/ep_rew_mean", float(torch.cat(self.episode_returns).mean()), step)
            self.episode_returns.clear()
        w.add_scalar("train/epsilon", self.exploration.epsilon(step - 1), step)
        w.add_scalar(
            "time/fps",
            self.log_every * self.env.num_envs / max(time.perf_counter() - self._clock, 1e-9),
            step,
        )
        self._clock = time.perf_counter()

    def record_episodes(self) -> EpisodeRecorder:
        """From the next step on, record every episode that ends (its trial, length and
        whether it reached the goal) in a fresh :class:`rl.metrics.EpisodeRecorder`,
        ``self.episodes``, which is returned; e.g. before a scored segment."""
        self.episodes = EpisodeRecorder(self.env.num_envs)
        return self.episodes

    def restart(self) -> torch.Tensor:
        """Re-initialise every trial's episode (the start of a stage repetition)."""
        self.held.zero_()
        self.episode_steps.zero_()
        self.episode_return.zero_()
        obs = self.env.reset()
        self.critic.reset(None, obs)
        return obs

    def run(
        self,
        steps: int,
        restarts=(),
        shaping=None,
        *,
        checkpoint: str | os.PathLike | None = None,
        checkpoint_every: int | None = None,
    ) -> torch.Tensor:
        """Train until ``steps`` steps have been taken; returns the goal records
        (steps // log_every, B).

        A trainer restored with :meth:`load_checkpoint` continues from the step it was
        saved at and ends exactly as an uninterrupted run would.

        Args:
            restarts: steps at which every trial's episode is re-initialised.
            shaping: ``{attribute: schedule}``: environment attributes set from schedules
                of the step as training goes (goal shaping, ch. 6: e.g. ``goal_steps`` of
                the Modified Mountain Car, ``x_goal`` of the Mountain Car).
            checkpoint, checkpoint_every: write :meth:`save_checkpoint` to this path every
                ``checkpoint_every`` steps (and at the end).
        """
        restarts, shaping = set(restarts), dict(shaping or {})
        for name in shaping:
            if not hasattr(self.env, name):
                raise ValueError(f"shaping names {name!r}, which the environment lacks")
        if (checkpoint is None) != (checkpoint_every is None):
            raise ValueError("give checkpoint and checkpoint_every together")
        if checkpoint_every is not None and (
            isinstance(checkpoint_every, bool)
            or not isinstance(checkpoint_every, int)
            or checkpoint_every <= 0
        ):
            raise ValueError(
                f"checkpoint_every must be a positive integer, got {checkpoint_every!r}"
            )
        self._clock = time.perf_counter()
        self.large_threads = torch.get_num_threads()
        with threads(self.step_threads):
            self._train(steps, restarts, shaping, checkpoint, checkpoint_every)
        return self.recorder.records

    def _train(self, steps, restarts, shaping, checkpoint, checkpoint_every) -> None:
        obs = self.restart() if self.step_count == 0 else self.env.observation
        for step in range(self.step_count, steps):
            for name, schedule in shaping.items():
                value = schedule(step)
                if getattr(self.env, name) != value:
                    setattr(self.env, name, value)
                    self._shaping_changed()
            if step in restarts and step > 0:
                obs = self.restart()
            obs = self.step(step, obs)
            self.step_count = step + 1
            if checkpoint_every is not None and self.step_count % checkpoint_every == 0:
                self.save_checkpoint(checkpoint)
        if checkpoint is not None and self.step_count % checkpoint_every:
            self.save_checkpoint(checkpoint)

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        """The whole running state: critic, environment, random streams, exploration,
        goal records and the trainer's own memory (tensors, numbers, lists and dicts only)."""
        if not hasattr(self.env, "state_dict"):
            raise TypeError(f"{type(self.env).__name__} cannot be checkpointed (no state_dict)")
        return {
            "step": self.step_count,
            "critic": self.critic.state_dict(),
            "env": self.env.state_dict(),
            "rng": self.rng.state_dict(),
            "draws": self.draws.state_dict(),
            "held": self.held.clone(),
            "held_action": self.held_action.clone(),
            "episode_steps": self.episode_steps.clone(),
            "episode_lengths": list(self.episode_lengths),
            "episode_return": self.episode_return.clone(),
            "episode_returns": list(self.episode_returns),
            "shortest_goal_episode": self.shortest_goal_episode.clone(),
            "recorder": self.recorder.state_dict(),
            "episodes": None if self.episodes is None else self.episodes.state_dict(),
            "trainer": self._trainer_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`'s state, all of it or none: a state that does not fit
        this trainer (other settings, another environment) raises a ValueError and leaves
        the trainer as it was."""
        before = copy.deepcopy(self.state_dict())
        try:
            self._load_state(state)
        except Exception as error:
            self._load_state(before)
            raise ValueError(
                f"the state does not fit this {type(self).__name__} ({type(error).__name__}: "
                f"{error}); the trainer is unchanged"
            ) from error

    def _load_state(self, state: dict) -> None:
        self.critic.load_state_dict(state["critic"])
        self.env.load_state_dict(state["env"])
        self.rng.load_state_dict(state["rng"])
        self.draws.load_state_dict(state["draws"])
        self.held.copy_(state["held"])
        self.held_action.copy_(state["held_action"])
        self.episode_steps.copy_(state["episode_steps"])
        self.episode_lengths = list(state["episode_lengths"])
        self.episode_return.copy_(state["episode_return"])
        self.episode_returns = list(state["episode_returns"])
        self.shortest_goal_episode.copy_(state["shortest_goal_episode"])
        self.recorder.load_state_dict(state["recorder"])
        self.episodes = None
        if state.get("episodes") is not None:
            self.record_episodes().load_state_dict(state["episodes"])
        self._load_trainer_state(state["trainer"])
        self.step_count = int(state["step"])

    def save_checkpoint(self, path: str | os.PathLike) -> None:
        """Write :meth:`state_dict` to ``path`` atomically (a crash mid-write leaves the
        previous checkpoint)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(path.name + ".partial")
        torch.save(self.state_dict(), partial)
        os.replace(partial, path)

    def load_checkpoint(self, path: str | os.PathLike) -> None:
        """Restore a checkpoint written by :meth:`save_checkpoint` into this trainer, built
        with the same settings; ``run`` then continues from its step. A file that is not
        such a checkpoint (truncated, another format, another trainer's) raises a
        ValueError naming it, and the trainer is unchanged."""
        try:
            state = torch.load(path, weights_only=True)
        except FileNotFoundError:
            raise
        except Exception as error:  # EOFError, RuntimeError, UnpicklingError, OSError …
            raise ValueError(
                f"{os.fspath(path)} is truncated or not a checkpoint ({type(error).__name__}: "
                f"{error})"
            ) from error
        if not isinstance(state, dict) or "step" not in state or "critic" not in state:
            raise ValueError(f"{os.fspath(path)} is not a trainer checkpoint")
        self.load_state_dict(state)

    def _trainer_state(self) -> dict:
        return {}

    def _load_trainer_state(self, state: dict) -> None:
        pass

    def step(self, step: int, obs: torch.Tensor) -> torch.Tensor:
        """One training step from observations ``obs``; returns the next observations."""
        raise NotImplementedError
