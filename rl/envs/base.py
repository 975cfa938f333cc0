"""The batched-environment interface shared by every environment in :mod:`rl.envs`."""

from __future__ import annotations

import torch

from torch_esn import checks

from ..streams import StreamRNG

_INDEX_DTYPES = (torch.int8, torch.int16, torch.int32, torch.int64)

ACTION_VALUES = (-1.0, 0.0, 1.0)  # action index 0, 1, 2 → torque/force −1, 0, +1


class BatchedEnv:
    """B independent copies of one environment, stepped as one tensor program.

    Subclasses define ``state_size``, the ``observation`` property, ``_initial_state(mask)``,
    ``advance(state, force)`` and ``at_goal(state)`` (public: analyses and yardsticks
    advance given states and test them without stepping the environment); this class does
    the bookkeeping:
    rewards (−1 per step, ``goal_reward`` on reaching the goal), termination, truncation
    after ``max_steps``, masked resets and action checking. Action index i applies the force
    (or torque) ``action_values[i]``: −1, 0, +1 for the thesis's problems.

    Every element has its own random stream (:class:`rl.streams.StreamRNG`): element b of
    an environment seeded s behaves exactly as a one-element environment seeded s + b.

    Attributes:
        full_state: (B, S) the complete state.
        observation: (B, M) the observed part (see ``observe`` of each environment).
        steps: (B,) steps since the element's last reset.
    """

    state_size: int
    action_values = ACTION_VALUES
    goal_reward = 0.0

    def __init__(
        self,
        num_envs: int = 1,
        *,
        seed: int | None = None,
        max_steps: int | None = None,
        device: torch.device | str | None = None,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs <= 0:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if max_steps is not None and (not isinstance(max_steps, int) or max_steps <= 0):
            raise ValueError(f"max_steps must be a positive integer or None, got {max_steps!r}")
        self.num_envs = num_envs
        self.max_steps = max_steps
        self.device = checks.device("device", device)
        self.dtype = checks.floating_dtype("dtype", dtype)
        self.rng = StreamRNG(num_envs, seed, self.device)
        self.full_state = torch.zeros(num_envs, self.state_size, device=self.device, dtype=dtype)
        self.steps = torch.zeros(num_envs, dtype=torch.int64, device=self.device)
        self._forces = torch.tensor(self.action_values, device=self.device, dtype=dtype)
        self.reset()

    @property
    def num_actions(self) -> int:
        return len(self.action_values)

    # -------------------------------------------------------------- to override
    def _initial_state(self, mask: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def advance(self, state: torch.Tensor, force: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def at_goal(self, state: torch.Tensor) -> torch.Tensor:
        """Whether states (n, S) lie in the goal, (n,) bool: a pure test of the given
        states, for analyses and yardsticks as well as for :meth:`step`."""
        raise NotImplementedError

    def _goal_step(self, state: torch.Tensor) -> torch.Tensor:
        """The goal test of the step just taken to ``state`` (B, S); a goal that must be
        held for several steps counts them here."""
        return self.at_goal(state)

    @property
    def observation(self) -> torch.Tensor:
        raise NotImplementedError

    def render(self, index: int = 0):
        """An RGB image (H, W, 3) uint8 of element ``index`` (NumPy), where implemented."""
        raise NotImplementedError(f"{type(self).__name__} has no rendering")

    # -------------------------------------------------------------- interface
    def _all(self) -> torch.Tensor:
        return torch.ones(self.num_envs, dtype=torch.bool, device=self.device)

    def _check_mask(self, mask) -> torch.Tensor:
        if mask is None:
            return self._all()
        return checks.mask("mask", mask, self.num_envs).to(self.device)

    def reset(self, mask: torch.Tensor | None = None) -> torch.Tensor:
        """Reset the elements selected by ``mask`` (B,) bool (all when None); returns the
        observation of every element."""
        mask = self._check_mask(mask)
        start = self._initial_state(mask)
        self.full_state = torch.where(mask[:, None], start, self.full_state)
        self.steps = torch.where(mask, 0, self.steps)
        self._on_reset(mask)
        return self.observation

    def _on_reset(self, mask: torch.Tensor) -> None:
        """Hook for subclasses with more per-element state."""

    # settings a training run may change (goal shaping), saved with the state
    _state_attributes: tuple[str, ...] = ()

    def state_dict(self) -> dict:
        """Everything a resumed run needs: the state, step counts, random streams and the
        shaping settings (tensors and numbers only)."""
        state = {
            "full_state": self.full_state.clone(),
            "steps": self.steps.clone(),
            "rng": self.rng.state_dict(),
            "attributes": {name: getattr(self, name) for name in self._state_attributes},
        }
        extra = self._extra_state()
        if extra:
            state["extra"] = extra
        return state

    def load_state_dict(self, state: dict) -> None:
        if tuple(state["full_state"].shape) != tuple(self.full_state.shape):
            raise ValueError(
                f"the state is of {tuple(state['full_state'].shape)}, this environment of "
                f"{tuple(self.full_state.shape)}"
            )
        self.full_state = state["full_state"].to(self.full_state).clone()
        self.steps = state["steps"].to(self.steps).clone()
        self.rng.load_state_dict(state["rng"])
        for name, value in state["attributes"].items():
            setattr(self, name, value)
        self._load_extra_state(state.get("extra", {}))

    def _extra_state(self) -> dict:
        return {}

    def _load_extra_state(self, state: dict) -> None:
        pass

    def set_state(self, state: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        """Overwrite the full state (B, S) of the masked elements (all when None)."""
        mask = self._check_mask(mask)
        if not isinstance(state, torch.Tensor) or state.shape != self.full_state.shape:
            got = tuple(state.shape) if isinstance(state, torch.Tensor) else type(state).__name__
            raise ValueError(f"state must have shape {tuple(self.full_state.shape)}, got {got}")
        if not checks.all_finite(state) or state.dtype == torch.bool:
            raise ValueError("state must hold finite numbers (no NaN or inf)")
        state = state.to(self.full_state)
        self.full_state = torch.where(mask[:, None], state, self.full_state)

    def check_action(self, action) -> torch.Tensor:
        if not isinstance(action, torch.Tensor):
            raise TypeError(
                f"action must be a torch.Tensor of shape ({self.num_envs},), "
                f"got {type(action).__name__}"
            )
        if action.shape != (self.num_envs,):
            raise ValueError(
                f"action must have shape ({self.num_envs},), got {tuple(action.shape)}"
            )
        if action.device != self.device:
            raise ValueError(
                f"action is on {action.device} but the environment is on {self.device}"
            )
        if action.dtype not in _INDEX_DTYPES:
            why = (
                " (uint8 and bool tensors index as masks)"
                if action.dtype
                in (
                    torch.uint8,
                    torch.bool,
                )
                else ""
            )
            raise ValueError(
                f"action must hold signed integer indices 0 … {self.num_actions - 1}, got dtype "
                f"{action.dtype}{why}"
            )
        action = action.long()
        low, high = torch.aminmax(action)
        if low < 0 or high >= self.num_actions:
            bad = action[(action < 0) | (action >= self.num_actions)][:5].tolist()
            raise ValueError(f"action indices must be in [0, {self.num_actions}), got {bad}")
        return action

    def step(self, action: torch.Tensor):
        """Advance every element by one control step.

        Args:
            action: (B,) integer indices (int64, or int8/16/32) into ``action_values``.

        Returns:
            ``(observation, reward, terminated, truncated, info)``: observation (B, M);
            reward (B,) −1, or ``goal_reward`` on the step that reaches the goal;
            terminated (B,) bool, goal reached; truncated (B,) bool, ``max_steps`` reached
            without the goal; info a dict (empty). Finished elements are not reset: call
            :meth:`reset` with ``terminated | truncated``.
        """
        action = self.check_action(action)
        force = self._forces[action]
        self.full_state = self.advance(self.full_state, force)
        self.steps = self.steps + 1
        terminated = self._goal_step(self.full_state)
        reward = torch.where(terminated, self.goal_reward, -1.0).to(self.dtype)
        if self.max_steps is None:
            truncated = torch.zeros_like(terminated)
        else:
            truncated = (self.steps >= self.max_steps) & ~terminated
        return self.observation, reward, terminated, truncated, {}
