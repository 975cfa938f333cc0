"""Reservoir memory as Gymnasium wrappers: the echo state of the observations so far
appended to each observation, for one environment and for vector environments, so any
algorithm of any library (sb3's PPO, DQN, SAC; CleanRL's scripts) gets memory without
backpropagation through time."""

from __future__ import annotations

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorWrapper
from gymnasium.vector.utils import batch_space

from .memory import EchoStateMemory

# Bounds wider than this are no bounds (CartPole's velocities are bounded by float32's
# largest number): those entries enter the reservoir unscaled.
_WIDEST_SCALED_BOUND = 1e6
PREVIOUS_ACTIONS = (None, "value", "one-hot")


def _observation_box(space) -> spaces.Box:
    if not isinstance(space, spaces.Box) or len(space.shape) != 1:
        raise ValueError(
            f"the observation space must be a one-dimensional Box, got {space}; flatten it "
            "first (gymnasium.wrappers.FlattenObservation)"
        )
    return space


def input_normalisation(space: spaces.Box) -> tuple[np.ndarray, np.ndarray]:
    """Centre c and half-width s of a Box's bounds where they are finite with a half-width
    of at most 1e6 (0 and 1 elsewhere): (o − c)/s then lies in [−1, 1]."""
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)
    bounded = np.isfinite(low) & np.isfinite(high) & (high - low <= 2 * _WIDEST_SCALED_BOUND)
    bounded &= high > low
    low, high = np.where(bounded, low, -1.0), np.where(bounded, high, 1.0)
    return (low + high) / 2, (high - low) / 2


class ActionEncoding:
    """e(a), how the previous action enters the reservoir: ``"value"`` — a ``Discrete(n)``
    index scaled onto [−1, 1] (ordered actions: torques, forces) or a ``Box`` action scaled
    by its bounds; ``"one-hot"`` — n columns for ``Discrete(n)`` (unordered actions)."""

    def __init__(self, space, kind: str | None) -> None:
        if kind not in PREVIOUS_ACTIONS:
            raise ValueError(f"previous_action must be one of {PREVIOUS_ACTIONS}, got {kind!r}")
        self.kind, self.space = kind, space
        if kind is None:
            self.size = 0
        elif isinstance(space, spaces.Discrete):
            self.size = int(space.n) if kind == "one-hot" else 1
            self._eye = np.eye(self.size)
        elif isinstance(space, spaces.Box) and len(space.shape) == 1 and kind == "value":
            self.size = space.shape[0]
            self.center, self.scale = input_normalisation(space)
        else:
            raise ValueError(
                f"previous_action={kind!r} needs a Discrete action space"
                + ("" if kind == "one-hot" else " or a one-dimensional Box")
                + f", got {space}"
            )

    def __call__(self, actions, batch: int, dtype) -> np.ndarray | None:
        """(B, A) encodings of ``batch`` actions (None when the action is not fed)."""
        if self.kind is None:
            return None
        a = np.asarray(actions)
        if isinstance(self.space, spaces.Discrete):
            index = a.reshape(batch).astype(np.int64) - int(self.space.start)
            if self.kind == "one-hot":
                return self._eye[index].astype(dtype, copy=False)
            n = int(self.space.n)
            return (index * (2.0 / max(n - 1, 1)) - (1.0 if n > 1 else 0.0)).astype(dtype)[:, None]
        value = (a.reshape(batch, self.size).astype(np.float64) - self.center) / self.scale
        return value.astype(dtype)


def _memory(observation_space, encoding, hidden_size, episode_start, seed, dtype, kw):
    if dtype in ("float32", "float64"):  # as a recorded spec gives it back
        dtype = getattr(torch, dtype)
    center, scale = input_normalisation(observation_space)
    return EchoStateMemory(
        observation_space.shape[0],
        hidden_size,
        action_size=encoding.size,
        center=torch.as_tensor(center),
        scale=torch.as_tensor(scale),
        episode_start=episode_start,
        seed=seed,
        dtype=dtype,
        **kw,
    )


def _augmented_box(space: spaces.Box, memory: EchoStateMemory, include_observation: bool):
    np_dtype = torch.empty(0, dtype=memory.dtype).numpy().dtype
    bound = np.full(memory.hidden_size, memory.state_bound, dtype=np_dtype)
    if not include_observation:
        return spaces.Box(-bound, bound, dtype=np_dtype)
    low = np.concatenate([space.low.astype(np_dtype), -bound])
    high = np.concatenate([space.high.astype(np_dtype), bound])
    return spaces.Box(low, high, dtype=np_dtype)


class _EchoStateAugmentation:
    """What the single and the vector wrappers share: the memory, its NumPy update, the
    echo states (B, N) and the augmented observations [o, x]."""

    def _setup(
        self,
        observation_space,
        action_space,
        hidden_size,
        previous_action,
        include_observation,
        episode_start,
        seed,
        dtype,
        reservoir,
    ):
        self.encoding = ActionEncoding(action_space, previous_action)
        self.memory = _memory(
            _observation_box(observation_space),
            self.encoding,
            hidden_size,
            episode_start,
            seed,
            dtype,
            reservoir,
        )
        self.update = self.memory.arrays()
        self.include_observation = include_observation
        self.echo_state: np.ndarray | None = None  # (B, N), after the first reset
        return _augmented_box(observation_space, self.memory, include_observation)

    def _previous(self, actions) -> np.ndarray | None:
        return self.encoding(actions, self._batch, self.update.dtype)

    def _augment(self, obs, state: np.ndarray) -> np.ndarray:
        if not self.include_observation:
            return state.copy()
        obs = np.asarray(obs, dtype=state.dtype).reshape(state.shape[0], -1)
        return np.concatenate([obs, state], -1)

    def state_dict(self) -> dict:
        """The echo states (B, N) as a tensor (the reservoir is its seed's): save it with
        the environment's own state to resume its episodes."""
        if self.echo_state is None:
            raise RuntimeError("reset the environment before saving its echo state")
        return {"echo_state": torch.from_numpy(self.echo_state.copy()), **self._extra_state()}

    def _extra_state(self) -> dict:
        return {}

    def _load_extra_state(self, state: dict) -> None:
        pass

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`'s echo states."""
        echo = state.get("echo_state") if isinstance(state, dict) else None
        shape = (self._batch, self.memory.hidden_size)
        if not isinstance(echo, torch.Tensor) or tuple(echo.shape) != shape:
            got = tuple(echo.shape) if isinstance(echo, torch.Tensor) else type(echo).__name__
            raise ValueError(f"echo_state must be a tensor of shape {shape}, got {got}")
        self._load_extra_state(state)
        self.echo_state = echo.detach().cpu().numpy().astype(self.update.dtype)


class EchoStateObservation(
    _EchoStateAugmentation, gymnasium.Wrapper, gymnasium.utils.RecordConstructorArgs
):
    """One environment's observation o(t) with its echo state x(t) appended: [o(t), x(t)]
    (:class:`~rl.wrappers.EchoStateMemory`; x alone with ``include_observation=False``).

    Args:
        env: a Gymnasium environment with a one-dimensional ``Box`` observation space.
        hidden_size: N, the reservoir's units.
        previous_action: also feed a(t−1): None (default), ``"value"`` (a Discrete index
            scaled onto [−1, 1], or a Box action scaled by its bounds) or ``"one-hot"``.
        include_observation: return [o, x] (default) or x only.
        episode_start: ``"zero"`` or ``"rest"`` (:class:`~rl.wrappers.EchoStateMemory`).
        seed: the reservoir's draw: every copy of an environment wrapped with the same seed
            has the same reservoir, whatever the environment's own seed.
        dtype: of the reservoir and the echo states, ``torch.float32`` or ``torch.float64``
            (or their names; the update runs in NumPy, on the CPU).
        reservoir: the reservoir's settings (``spectral_radius``, ``leak_rate``,
            ``input_scale``, ``density``, …; :class:`torch_esn.Reservoir`).

    Example::

        env = EchoStateObservation(MaskVelocity(gymnasium.make("CartPole-v1")))
        model = stable_baselines3.PPO("MlpPolicy", env).learn(50_000)
    """

    def __init__(
        self,
        env: gymnasium.Env,
        hidden_size: int = 100,
        *,
        previous_action: str | None = None,
        include_observation: bool = True,
        episode_start: str = "zero",
        seed: int = 0,
        dtype: torch.dtype = torch.float32,
        **reservoir,
    ) -> None:
        gymnasium.utils.RecordConstructorArgs.__init__(
            self,
            hidden_size=hidden_size,
            previous_action=previous_action,
            include_observation=include_observation,
            episode_start=episode_start,
            seed=seed,
            dtype=str(dtype).removeprefix("torch."),  # JSON-able, as Gymnasium's specs need
            **reservoir,
        )
        gymnasium.Wrapper.__init__(self, env)
        self._batch = 1
        self.observation_space = self._setup(
            env.observation_space,
            env.action_space,
            hidden_size,
            previous_action,
            include_observation,
            episode_start,
            seed,
            dtype,
            reservoir,
        )

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.echo_state = self.update.start(np.asarray(obs).reshape(1, -1))
        return self._augment(obs, self.echo_state)[0], info

    def step(self, action):
        if self.echo_state is None:
            raise RuntimeError("reset the environment before stepping it")
        obs, reward, terminated, truncated, info = self.env.step(action)
        obs_row = np.asarray(obs).reshape(1, -1)
        self.echo_state = self.update.step(obs_row, self.echo_state, self._previous(action))
        return self._augment(obs, self.echo_state)[0], reward, terminated, truncated, info


class VectorEchoStateObservation(_EchoStateAugmentation, VectorWrapper):
    """A vector environment's observations with their echo states appended, (B, M + N):
    one batched reservoir step per vector step, episodes restarted per element under
    every autoreset mode — ``NEXT_STEP`` (the step after an episode's end resets it),
    ``SAME_STEP`` (the step that ends it resets it; ``info["final_obs"]`` gets the final
    observation's echo state too) and ``DISABLED`` (``reset(options={"reset_mask": m})``).

    Arguments as :class:`EchoStateObservation`'s.
    """

    def __init__(
        self,
        env: gymnasium.vector.VectorEnv,
        hidden_size: int = 100,
        *,
        previous_action: str | None = None,
        include_observation: bool = True,
        episode_start: str = "zero",
        seed: int = 0,
        dtype: torch.dtype = torch.float32,
        **reservoir,
    ) -> None:
        VectorWrapper.__init__(self, env)
        self._batch = env.num_envs
        self.autoreset_mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        self.single_observation_space = self._setup(
            env.single_observation_space,
            env.single_action_space,
            hidden_size,
            previous_action,
            include_observation,
            episode_start,
            seed,
            dtype,
            reservoir,
        )
        self.observation_space = batch_space(self.single_observation_space, env.num_envs)
        self._restarting = np.zeros(env.num_envs, dtype=bool)  # NEXT_STEP: reset next step

    def _extra_state(self) -> dict:  # which elements' next observation starts an episode
        return {"restarting": torch.from_numpy(self._restarting.copy())}

    def _load_extra_state(self, state: dict) -> None:
        restarting = state.get("restarting")
        if not isinstance(restarting, torch.Tensor) or restarting.shape != (self._batch,):
            raise ValueError(f"restarting must be a bool tensor of shape ({self._batch},)")
        self._restarting = restarting.cpu().numpy().astype(bool)

    def reset(self, *, seed=None, options=None):
        # read before the env's reset, which takes the mask out of options
        mask = None if options is None else options.get("reset_mask")
        obs, info = self.env.reset(seed=seed, options=options)
        obs = np.asarray(obs)
        if mask is None or self.echo_state is None:
            self.echo_state = self.update.start(obs)
            self._restarting[:] = False
        else:
            mask = np.asarray(mask, dtype=bool)
            self.echo_state = self.update.restart(self.echo_state, mask, obs)
            self._restarting[mask] = False
        return self._augment(obs, self.echo_state), info

    def step(self, actions):
        if self.echo_state is None:
            raise RuntimeError("reset the environment before stepping it")
        obs, reward, terminated, truncated, info = self.env.step(actions)
        obs = np.asarray(obs)
        previous = self._previous(actions)
        state = self.update.step(obs, self.echo_state, previous)
        ended = np.logical_or(terminated, truncated)
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            # the rows whose episode ended last step show a first observation now
            state = self.update.restart(state, self._restarting, obs)
            self._restarting = ended
        elif self.autoreset_mode == AutoresetMode.SAME_STEP and ended.any():
            # the rows that ended show their next episode's first observation; their final
            # observation, in info, gets the echo state it leads to
            final = np.stack(info["final_obs"][ended])
            action = None if previous is None else previous[ended]
            augmented = self._augment(
                final, self.update.step(final, self.echo_state[ended], action)
            )
            info = dict(info)
            final_obs = np.array(info["final_obs"], dtype=object)
            for j, i in enumerate(np.flatnonzero(ended)):  # object cells, as Gymnasium fills them
                final_obs[i] = augmented[j]
            info["final_obs"] = final_obs
            state = self.update.restart(state, ended, obs)
        self.echo_state = state
        return self._augment(obs, state), reward, terminated, truncated, info


class MaskVelocity(gymnasium.ObservationWrapper, gymnasium.utils.RecordConstructorArgs):
    """Zeroes the velocity entries of an observation, as the RL Zoo's ``*NoVel`` tasks do
    (the observation space is unchanged): a partially observed task from a fully observed
    one. The entries of the environments in :data:`VELOCITY_INDICES` are known; give
    ``indices`` for others."""

    def __init__(self, env: gymnasium.Env, indices=None) -> None:
        gymnasium.utils.RecordConstructorArgs.__init__(self, indices=indices)
        gymnasium.ObservationWrapper.__init__(self, env)
        space = _observation_box(env.observation_space)
        if indices is None:
            env_id = None if env.spec is None else env.spec.id
            if env_id not in VELOCITY_INDICES:
                raise ValueError(
                    f"no velocity entries are known for {env_id!r} (known: "
                    f"{', '.join(VELOCITY_INDICES)}); give indices"
                )
            indices = VELOCITY_INDICES[env_id]
        indices = [int(i) for i in indices]
        if any(not 0 <= i < space.shape[0] for i in indices):
            raise ValueError(f"indices must lie in [0, {space.shape[0]}), got {indices}")
        self.indices = indices
        self.mask = np.ones(space.shape, dtype=space.dtype)
        self.mask[indices] = 0

    def observation(self, observation):
        return observation * self.mask


# The RL Zoo's velocity entries (rl_zoo3.wrappers.MaskVelocityWrapper), and Acrobot-v1's.
VELOCITY_INDICES = {
    "CartPole-v1": (1, 3),
    "MountainCar-v0": (1,),
    "MountainCarContinuous-v0": (1,),
    "Pendulum-v1": (2,),
    "LunarLander-v3": (2, 3, 5),
    "LunarLanderContinuous-v3": (2, 3, 5),
    "Acrobot-v1": (4, 5),
}
