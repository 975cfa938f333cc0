"""Reservoir memory for TorchRL (the ``torchrl`` extra): a ``Transform`` that writes each
step's echo state into the tensordict, so TorchRL's collectors, policies and losses (PPO,
SAC, …) run unchanged, with the state carried by the tensordict as TorchRL's recurrent
modules carry theirs."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, MultiCategorical, MultiOneHot
from torchrl.envs.transforms import Transform

from .memory import EchoStateMemory


class EchoStateTransform(Transform):
    r"""Appends the echo state x(t) of the observations so far to a TorchRL environment's
    tensordicts, under ``out_key`` (default ``"echo_state"``), shape (*batch, N):

    .. math:: x(t) = f\big(x(t-1), o(t), e(a(t-1))\big), \qquad x(0) = f(0, o(0), 0)

    (the update of :class:`~rl.wrappers.EchoStateMemory`; ``episode_start="rest"`` starts
    from the rest state instead). The state lives in the tensordict — x(t−1) is read from
    the root of the step's tensordict, x(t) written to its ``"next"`` — so batched,
    parallel and serial environments and collectors need nothing else. A reset sets x(0)
    for the elements that ``"_reset"`` marks (all when it is absent) and keeps the others'.
    Concatenate it with the observation for an MLP policy
    (``CatTensors(["observation", "echo_state"], "observation_memory")``).

    Args:
        observation_size: M, the size of ``in_key``'s last dimension.
        hidden_size: N.
        in_key, out_key: the observation read and the echo state written.
        action_key: also feed the previous action, read from this key (None: not fed);
            ``action_size`` then gives its encoded size (see :meth:`for_env`).
        center, scale: observation normalisation, (M,) each (default none).
        episode_start, seed, dtype, reservoir: :class:`~rl.wrappers.EchoStateMemory`'s.

    Example::

        base = GymEnv("CartPole-v1")
        env = TransformedEnv(base, EchoStateTransform.for_env(base, 100))
    """

    def __init__(
        self,
        observation_size: int,
        hidden_size: int = 100,
        *,
        in_key: str = "observation",
        out_key: str = "echo_state",
        action_key: str | None = None,
        action_size: int = 0,
        action_spec=None,
        center: torch.Tensor | None = None,
        scale: torch.Tensor | None = None,
        episode_start: str = "zero",
        seed: int = 0,
        dtype: torch.dtype = torch.float32,
        **reservoir,
    ) -> None:
        super().__init__(in_keys=[in_key], out_keys=[out_key])
        if (action_key is None) != (action_size == 0):
            raise ValueError(
                f"give action_key and a positive action_size together, got action_key="
                f"{action_key!r} and action_size={action_size!r}"
            )
        self.in_key, self.out_key, self.action_key = in_key, out_key, action_key
        self.action_spec = action_spec
        self.memory = EchoStateMemory(
            observation_size,
            hidden_size,
            action_size=action_size,
            center=center,
            scale=scale,
            episode_start=episode_start,
            seed=seed,
            dtype=dtype,
            **reservoir,
        )

    @classmethod
    def for_env(
        cls,
        env,
        hidden_size: int = 100,
        *,
        in_key: str = "observation",
        previous_action: bool = False,
        **kwargs,
    ) -> EchoStateTransform:
        """The transform for ``env`` (a TorchRL ``EnvBase``): the observation's size and,
        where its spec is bounded, its normalisation; with ``previous_action`` the action
        fed too — one-hot for ``OneHot`` and ``Categorical`` specs, scaled by the bounds
        for ``Bounded`` ones."""
        spec = env.observation_spec[in_key]
        size = int(spec.shape[-1])
        if isinstance(spec, Bounded):
            low, high = spec.space.low.reshape(-1, size)[0], spec.space.high.reshape(-1, size)[0]
            finite = torch.isfinite(low) & torch.isfinite(high) & (high > low)
            finite &= (high - low) <= 2e6
            kwargs.setdefault("center", torch.where(finite, (low + high) / 2, 0.0))
            kwargs.setdefault("scale", torch.where(finite, (high - low) / 2, 1.0))
        if previous_action:
            action_spec = env.full_action_spec[env.action_key]
            kwargs.update(
                action_key=env.action_key,
                action_size=_encoded_size(action_spec),
                action_spec=action_spec,
            )
        return cls(size, hidden_size, in_key=in_key, **kwargs)

    def _encode(self, action: torch.Tensor, rows: int) -> torch.Tensor:
        spec = self.action_spec
        like = self.memory.center
        if isinstance(spec, Categorical):
            n = int(spec.space.n)
            return torch.nn.functional.one_hot(action.reshape(rows).long(), n).to(like)
        action = action.reshape(rows, -1).to(like)
        if isinstance(spec, Bounded):
            low = spec.space.low.reshape(-1, action.shape[-1])[0].to(like)
            high = spec.space.high.reshape(-1, action.shape[-1])[0].to(like)
            action = (action - (low + high) / 2) / ((high - low) / 2)
        return action

    def _rows(self, obs: torch.Tensor) -> torch.Tensor:
        return obs.reshape(-1, obs.shape[-1]).to(self.memory.center)

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        obs = tensordict_reset.get(self.in_key)
        batch = obs.shape[:-1]
        start = self.memory.start(self._rows(obs))
        reset = None if tensordict is None else tensordict.get("_reset", None)
        previous = None if tensordict is None else tensordict.get(self.out_key, None)
        if reset is not None and previous is not None:
            keep = ~reset.reshape(-1).to(start.device)
            start = torch.where(keep.unsqueeze(-1), self._rows(previous), start)
        tensordict_reset.set(self.out_key, start.reshape(*batch, -1).to(obs.device))
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        obs = next_tensordict.get(self.in_key)
        batch = obs.shape[:-1]
        h = self._rows(tensordict.get(self.out_key))
        action = None
        if self.action_key is not None:
            action = self._encode(tensordict.get(self.action_key), h.shape[0])
        state = self.memory(self._rows(obs), h, action)
        next_tensordict.set(self.out_key, state.reshape(*batch, -1).to(obs.device))
        return next_tensordict

    def transform_observation_spec(self, observation_spec):
        spec = observation_spec[self.in_key]
        bound = self.memory.state_bound
        observation_spec[self.out_key] = Bounded(
            low=-bound,
            high=bound,
            shape=(*spec.shape[:-1], self.memory.hidden_size),
            dtype=self.memory.dtype,
            device=spec.device,
        )
        return observation_spec


def _encoded_size(spec) -> int:
    if isinstance(spec, (Binary, MultiCategorical, MultiOneHot)):
        raise ValueError(
            f"previous_action=True supports OneHot, Categorical, Bounded and Unbounded action "
            f"specs, got {type(spec).__name__}"
        )
    if isinstance(spec, Categorical):
        return int(spec.space.n)
    return int(spec.shape[-1])  # OneHot, Bounded, Unbounded: the action as it is
