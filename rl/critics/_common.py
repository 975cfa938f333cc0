"""Pieces every critic shares: action encodings, masks, episode starts."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from ..envs.base import ACTION_VALUES

EPISODE_STARTS = ("zero", "rest")


def action_encoding(actions: Sequence[float] | int) -> torch.Tensor:
    """How a critic feeds the C candidate actions to its model, (C, A) float64.

    A sequence of C numbers is each action's *value* (a torque or force: the thesis's
    (−1, 0, +1)), one input column (A = 1); an int C encodes C unordered actions one-hot
    (A = C)."""
    if isinstance(actions, int) and not isinstance(actions, bool):
        if actions < 2:
            raise ValueError(f"actions must be at least 2 (one-hot), got {actions}")
        return torch.eye(actions, dtype=torch.float64)
    try:
        if isinstance(actions, str):
            raise TypeError
        values = [float(a) for a in actions]
    except (TypeError, ValueError):
        raise ValueError(
            f"actions must be a sequence of action values or a number of one-hot actions, "
            f"got {actions!r}"
        ) from None
    if len(values) < 2:
        raise ValueError(f"actions must hold at least 2 values, got {values}")
    return torch.tensor(values, dtype=torch.float64).unsqueeze(-1)


def default_actions(env=None) -> Sequence[float] | int:
    """The encoding an environment asks for: its ``action_values`` if it has them (forces,
    torques), else one-hot over its ``num_actions``."""
    if env is None:
        return ACTION_VALUES
    values = getattr(env, "action_values", None)
    return tuple(values) if values is not None else int(env.num_actions)


def trial_mask(mask, num_trials: int) -> torch.Tensor:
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


def check_episode_start(value) -> str:
    if value not in EPISODE_STARTS:
        raise ValueError(f"episode_start must be one of {list(EPISODE_STARTS)}, got {value!r}")
    return value


def first_observation(
    obs, num_trials: int, size: int, like: torch.Tensor, needed_by: str = 'episode_start="rest"'
) -> torch.Tensor:
    """``obs`` as a (num_trials, size) tensor like ``like``; a clear error otherwise, naming
    what needs it (``needed_by``)."""
    if not isinstance(obs, torch.Tensor) or obs.shape != (num_trials, size):
        got = tuple(obs.shape) if isinstance(obs, torch.Tensor) else type(obs).__name__
        raise ValueError(
            f"{needed_by} needs the first observations: obs of shape "
            f"({num_trials}, {size}), got {got}"
        )
    return obs.to(like)


def check_states(states, num_trials: int, size: int) -> torch.Tensor:
    """``states`` as a floating (num_trials, G, size) tensor; a clear error otherwise."""
    if (
        not isinstance(states, torch.Tensor)
        or states.dim() != 3
        or states.shape[0] != num_trials
        or states.shape[2] != size
    ):
        got = tuple(states.shape) if isinstance(states, torch.Tensor) else type(states).__name__
        raise ValueError(f"states must have shape ({num_trials}, G, {size}), got {got}")
    if not states.is_floating_point():
        raise TypeError(f"states must be floating point, got {states.dtype}")
    return states


def check_observation(obs, num_trials: int, size: int, like: torch.Tensor) -> torch.Tensor:
    """``obs`` as a (num_trials, size) tensor like ``like``; a clear error otherwise."""
    if not isinstance(obs, torch.Tensor) or obs.shape != (num_trials, size):
        got = tuple(obs.shape) if isinstance(obs, torch.Tensor) else type(obs).__name__
        raise ValueError(f"obs must have shape ({num_trials}, {size}), got {got}")
    return obs.to(like)
