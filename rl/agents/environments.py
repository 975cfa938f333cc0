"""The environments an agent accepts, turned into the batched interface its trainer runs."""

from __future__ import annotations

import gymnasium
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, SyncVectorEnv, VectorEnv
from gymnasium.wrappers.vector import TransformObservation

from ..critics._common import default_actions
from ..envs.gym import FromGymnasium
from ..wrappers.gym import input_normalisation


def as_batched(env, *, observe=None, action_values=None, seed: int = 0, device="cpu"):
    """``(batched env, spaces)`` for a Gymnasium ``Env``, a one-element Gymnasium
    ``VectorEnv`` (with ``AutoresetMode.DISABLED``), or one of the library's batched
    environments with one element. ``spaces``: the observation size, the actions (values
    or a number of one-hot actions), the Gymnasium action of index 0 and the observation's
    normalisation — a Gymnasium observation is centred and scaled by its finite bounds
    (:func:`rl.wrappers.input_normalisation`) before it reaches the critic.
    Refuses other action spaces, observation spaces and sizes with a message naming them."""
    if isinstance(env, gymnasium.Env):
        _check_spaces(env.observation_space, env.action_space)
        env = SyncVectorEnv([lambda: env], autoreset_mode=AutoresetMode.DISABLED)
    if isinstance(env, VectorEnv):
        if env.num_envs != 1:
            raise ValueError(
                f"an ESNAgent learns from one environment, got a vector env of {env.num_envs}"
            )
        _check_spaces(env.single_observation_space, env.single_action_space)
        size = env.single_observation_space.shape[0]
        if observe is not None and any(not 0 <= i < size for i in observe):
            raise ValueError(f"observe must index the {size} observation entries, got {observe}")
        center, scale = input_normalisation(env.single_observation_space)
        env = TransformObservation(env, lambda obs: (obs - center) / scale, env.observation_space)
        batched = FromGymnasium(
            env, observe=observe, action_values=action_values, rewards="native", seed=seed
        )
        return batched, _spaces(batched, batched.action_start, center.tolist(), scale.tolist())
    if observe is not None or action_values is not None:
        raise ValueError("observe and action_values apply to Gymnasium environments only")
    if env.num_envs != 1:
        raise ValueError(f"an ESNAgent learns from one environment, got {env.num_envs} trials")
    if env.device != torch.device(device):
        raise ValueError(f"the environment is on {env.device} but device is {device!r}")
    return env, _spaces(env, 0, None, None)


def _spaces(env, action_start: int, center, scale) -> dict:
    return dict(
        observation_size=int(env.observation.shape[-1]),
        actions=default_actions(env),
        action_start=action_start,
        center=center,
        scale=scale,
    )


def _check_spaces(observation_space, action_space) -> None:
    if not isinstance(action_space, spaces.Discrete):
        raise ValueError(f"an ESNAgent needs a Discrete action space, got {action_space}")
    if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
        raise ValueError(
            f"an ESNAgent needs a one-dimensional Box observation space, got "
            f"{observation_space}; flatten it first (gymnasium.wrappers.FlattenObservation)"
        )
