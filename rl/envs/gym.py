"""Gymnasium bridges, both ways (Gymnasium is the optional ``gym`` extra).

* :class:`GymEnv` and :class:`GymVectorEnv` expose a :class:`~rl.envs.base.BatchedEnv` as a
  Gymnasium single environment and a native ``VectorEnv`` (``AutoresetMode.SAME_STEP``: a
  finished element is reset inside the step that finished it, its last observation in
  ``info["final_obs"]``). :func:`register` registers all three environments under
  ``TorchESN/MountainCar-v0``, ``TorchESN/ModifiedMountainCar-v0`` and
  ``TorchESN/Acrobot-v0`` (done on import of this module).
* :class:`FromGymnasium` turns any Gymnasium vector environment (e.g. ``Acrobot-v1`` with
  its velocities masked) into the batched interface, so the trainers run on Gymnasium's
  own environments too.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..streams import StreamRNG
from .acrobot import Acrobot
from .base import BatchedEnv
from .mountain_car import ModifiedMountainCar, MountainCar

ENVIRONMENTS = {
    "TorchESN/MountainCar-v0": MountainCar,
    "TorchESN/ModifiedMountainCar-v0": ModifiedMountainCar,
    "TorchESN/Acrobot-v0": Acrobot,
}
# Episode limits (truncation). The thesis runs Mountain Car episodes without a limit and caps
# Acrobot episodes at 5000 steps (ch. 6.2.4); a Gymnasium user expects every episode to end.
# Mountain Car: 1000 steps, ≈ 40× the optimal mean of ≈ 26 steps (and the thesis counts
# goals per 1000 steps); Modified Mountain Car: 1000, ≈ 14× its ≈ 71-step minimum at
# T_goal = 3; Acrobot: the thesis's 5000 (Gymnasium's own Acrobot-v1 uses 500).
TIME_LIMITS = {
    "TorchESN/MountainCar-v0": 1000,
    "TorchESN/ModifiedMountainCar-v0": 1000,
    "TorchESN/Acrobot-v0": 5000,
}
RENDER_MODES = [None, "rgb_array"]


def _observation_space(env: BatchedEnv) -> spaces.Box:
    size = env.observation.shape[-1]
    return spaces.Box(-np.inf, np.inf, shape=(size,), dtype=np.float64)


def _check_render_mode(render_mode):
    if render_mode not in RENDER_MODES:
        raise ValueError(f"render_mode must be one of {RENDER_MODES}, got {render_mode!r}")
    return render_mode


def _integer_action(action, num_actions: int) -> int:
    """A Python int from an int, a NumPy integer or a 0-d integer array; a clear error
    for floats (1.7 is not action 1), bools and out-of-range values."""
    if isinstance(action, np.ndarray) and action.ndim == 0:
        action = action[()]
    if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)):
        raise ValueError(
            f"action must be an integer in [0, {num_actions}), got {action!r} "
            f"({type(action).__name__})"
        )
    return int(action)


class GymEnv(gymnasium.Env):
    """One copy of a batched environment as a ``gymnasium.Env`` (CPU, float64).

    ``render_mode="rgb_array"`` makes :meth:`render` return an RGB image of the state.
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self, env_class: type[BatchedEnv], render_mode: str | None = None, **kwargs
    ) -> None:
        self.render_mode = _check_render_mode(render_mode)
        self.env = env_class(1, **kwargs)
        self.observation_space = _observation_space(self.env)
        self.action_space = spaces.Discrete(self.env.num_actions)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.env.rng = StreamRNG(1, seed, self.env.device)
        return self.env.reset()[0].numpy().copy(), {}

    def step(self, action):
        action = _integer_action(action, self.env.num_actions)
        obs, reward, terminated, truncated, info = self.env.step(
            torch.tensor([action], dtype=torch.int64)
        )
        return (
            obs[0].numpy().copy(),
            float(reward[0]),
            bool(terminated[0]),
            bool(truncated[0]),
            info,
        )

    def render(self):
        if self.render_mode == "rgb_array":
            return self.env.render(0)
        return None


class GymVectorEnv(VectorEnv):
    """A batched environment as a native Gymnasium ``VectorEnv`` (one tensor program).

    ``reset(seed=s)`` seeds element b with ``s + b`` (as Gymnasium's vector environments
    do); ``reset(seed=[s_0, …])`` seeds element b with ``s_b``.
    """

    metadata: ClassVar[dict] = {
        "render_modes": ["rgb_array"],
        "render_fps": 30,
        "autoreset_mode": AutoresetMode.SAME_STEP,
    }

    def __init__(
        self,
        env_class: type[BatchedEnv],
        num_envs: int = 1,
        render_mode: str | None = None,
        **kwargs,
    ) -> None:
        self.render_mode = _check_render_mode(render_mode)
        self.env = env_class(num_envs, **kwargs)
        self.num_envs = num_envs
        self.single_observation_space = _observation_space(self.env)
        self.single_action_space = spaces.Discrete(self.env.num_actions)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)

    def reset(self, *, seed: int | Sequence[int] | None = None, options: dict | None = None):
        if seed is not None:
            self.env.rng = StreamRNG(self.num_envs, seed, self.env.device)
        mask = None
        if options and "reset_mask" in options:
            mask = torch.as_tensor(np.asarray(options["reset_mask"], dtype=bool))
        return self.env.reset(mask).cpu().numpy().copy(), {}

    def step(self, actions):
        actions = np.asarray(actions)
        if actions.dtype.kind not in "iu" or actions.shape != (self.num_envs,):
            raise ValueError(
                f"actions must be {self.num_envs} integers in [0, {self.env.num_actions}), "
                f"got {actions.dtype} of shape {actions.shape}"
            )
        action = torch.as_tensor(actions.astype(np.int64), device=self.env.device)
        obs, reward, terminated, truncated, _ = self.env.step(action)
        done = terminated | truncated
        info = {}
        if bool(done.any()):
            mask = done.cpu().numpy()
            final = np.empty(self.num_envs, dtype=object)
            for b in np.flatnonzero(mask):
                final[b] = obs[b].cpu().numpy().copy()
            info = {"final_obs": final, "_final_obs": mask}
            obs = self.env.reset(done)
        return (
            obs.cpu().numpy().copy(),
            reward.cpu().numpy(),
            terminated.cpu().numpy(),
            truncated.cpu().numpy(),
            info,
        )

    def render(self):
        if self.render_mode == "rgb_array":
            return tuple(self.env.render(b) for b in range(self.num_envs))
        return None


def register() -> None:
    """Register the environments with Gymnasium (idempotent), with :data:`TIME_LIMITS`."""
    for env_id, env_class in ENVIRONMENTS.items():
        if env_id in gymnasium.registry:
            continue
        limit = TIME_LIMITS[env_id]

        # the single env leaves its time limit to the TimeLimit wrapper Gymnasium puts
        # around it (spec.max_episode_steps, or make's max_episode_steps): one limit
        def single(env_class=env_class, **kw):
            return GymEnv(env_class, **{"max_steps": None, **kw})

        def vector(num_envs=1, env_class=env_class, limit=limit, max_episode_steps=None, **kw):
            steps = limit if max_episode_steps is None else max_episode_steps
            return GymVectorEnv(env_class, num_envs, **{"max_steps": steps, **kw})

        gymnasium.register(
            id=env_id,
            entry_point=single,
            vector_entry_point=vector,
            max_episode_steps=limit,
            disable_env_checker=True,
        )


register()


class FromGymnasium:
    """A Gymnasium vector environment in the batched interface of :class:`BatchedEnv`.

    Args:
        env: a ``gymnasium.vector.VectorEnv`` with ``AutoresetMode.DISABLED`` (the caller
            resets finished elements, as for every batched environment), a ``Discrete(n)``
            action space (of any ``start``: action index i is the env's action start + i)
            and Box observations.
        observe: indices of the observation entries to keep (e.g. ``[0, 1, 2, 3]`` for
            Acrobot-v1's cos/sin of the angles, masking its velocities); all when None.
        action_values: the force or torque each action applies, when actions have one
            (critics then feed the value; e.g. ``(-1, 0, 1)`` for Acrobot-v1); None: the
            actions are unordered and critics encode them one-hot.
        goal_reward: reward reported on a terminating step (−1 per step otherwise),
            so Gymnasium's own rewards need not follow the thesis's convention.
        rewards: ``"goal"`` (the convention above: termination is the goal) or
            ``"native"``: the environment's own rewards, for tasks whose termination is a
            failure (CartPole's +1 per step; the trainers still end the episode there, and
            their goal records then count failures).
        seed: passed to the first ``reset``.
    """

    def __init__(
        self,
        env: VectorEnv,
        *,
        observe: Sequence[int] | None = None,
        action_values: Sequence[float] | None = None,
        goal_reward: float = 0.0,
        rewards: str = "goal",
        seed: int | None = None,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        if rewards not in ("goal", "native"):
            raise ValueError(f"rewards must be 'goal' or 'native', got {rewards!r}")
        self.rewards = rewards
        mode = env.metadata.get("autoreset_mode")
        if mode != AutoresetMode.DISABLED:
            raise ValueError(
                "env must use AutoresetMode.DISABLED (the trainers reset finished elements "
                f"themselves), got {mode}; e.g. "
                "gymnasium.make_vec(..., vector_kwargs={'autoreset_mode': "
                "AutoresetMode.DISABLED})"
            )
        space = env.single_action_space
        if not isinstance(space, spaces.Discrete):
            raise ValueError(f"env must have a Discrete action space, got {space}")
        self.env, self.num_envs, self.num_actions = env, env.num_envs, int(space.n)
        self.action_start = int(space.start)  # index i is the env's action start + i
        if action_values is not None and len(action_values) != self.num_actions:
            raise ValueError(
                f"action_values must give one value per action ({self.num_actions}), "
                f"got {list(action_values)}"
            )
        self.action_values = None if action_values is None else tuple(action_values)
        self.observe = None if observe is None else list(observe)
        self.goal_reward, self.dtype = float(goal_reward), dtype
        self.device = torch.device("cpu")
        self._obs, _ = env.reset(seed=seed)

    @property
    def observation(self) -> torch.Tensor:
        obs = torch.as_tensor(np.asarray(self._obs), dtype=self.dtype)
        return obs if self.observe is None else obs[:, self.observe]

    def reset(self, mask: torch.Tensor | None = None) -> torch.Tensor:
        if mask is None:
            self._obs, _ = self.env.reset()
        elif bool(mask.any()):
            self._obs, _ = self.env.reset(options={"reset_mask": mask.cpu().numpy()})
        return self.observation

    def step(self, action: torch.Tensor):
        actions = action.cpu().numpy().astype(np.int64) + self.action_start
        obs, native, terminated, truncated, _ = self.env.step(actions)
        self._obs = obs
        terminated = torch.as_tensor(terminated, dtype=torch.bool)
        truncated = torch.as_tensor(truncated, dtype=torch.bool)
        if self.rewards == "native":
            reward = torch.as_tensor(np.asarray(native), dtype=self.dtype)
        else:
            reward = torch.where(terminated, self.goal_reward, -1.0).to(self.dtype)
        return self.observation, reward, terminated, truncated, {}
