"""FNNCritic: a feed-forward Q network per trial trained by TD backpropagation (Algorithm 2)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from ..envs.base import ACTION_VALUES
from ._common import (
    action_encoding,
    check_episode_start,
    check_observation,
    check_states,
    first_observation,
    trial_mask,
)


class FNNCritic(nn.Module):
    """A feed-forward Q network per trial: one tanh hidden layer and a linear output,
    input (observation…, a), weights U[−0.1, 0.1] (thesis ch. 4, Algorithm 2).

    ``frames=2`` with a position-only environment feeds (x_t, x_{t−1}, a): the two-frame
    baseline for a second-order-Markov problem (two positions give the velocity), the fair
    comparison for a critic that sees positions only. At an episode's start the previous
    frame is zero (``episode_start="zero"``) or the first observation itself (``"rest"``:
    the system was at rest, as Mountain Car's ẋ₀ = 0, so x_t − x_{t−1} reads 0 and not x₀).

    :meth:`update` is a TD step on the masked trials, by hand-written backpropagation with
    per-layer learning rates (0.05 hidden, 0.001 output in the thesis); the memory of a
    choice is the network input (B, I). Trial b's weights are drawn from seed ``seed + b``.

    Args:
        num_trials: B. hidden_size: H. observation_size: M. frames: 1 or 2.
        actions: action values (default (−1, 0, +1)) or a number of one-hot actions.
        hidden_rate, output_rate: the layers' TD rates. init_scale: weights U[−s, s].
    """

    def __init__(
        self,
        num_trials: int,
        hidden_size: int = 25,
        *,
        observation_size: int = 2,
        frames: int = 1,
        actions: Sequence[float] | int = ACTION_VALUES,
        hidden_rate: float = 0.05,
        output_rate: float = 0.001,
        init_scale: float = 0.1,
        episode_start: str = "zero",
        seed: int = 0,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        super().__init__()
        self.episode_start = check_episode_start(episode_start)
        if frames not in (1, 2):
            raise ValueError(f"frames must be 1 or 2, got {frames!r}")
        self.frames, self.observation_size = frames, observation_size
        self.hidden_rate, self.output_rate = hidden_rate, output_rate
        encoding = action_encoding(actions).to(dtype)  # (C, A)
        self.num_actions = encoding.shape[0]
        inputs = observation_size * frames + encoding.shape[1]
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
        self.register_buffer("actions", encoding)

    def inputs(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Network inputs for observations (B, M) and action encodings (B, C, A) →
        (B, C, I)."""
        frames = [obs] if self.frames == 1 else [obs, self.previous]
        state = torch.cat(frames, -1).unsqueeze(1).expand(-1, actions.shape[1], -1)
        return torch.cat([state, actions], -1)

    def _forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Hidden activations (B, C, H) and Q (B, C) for inputs x (B, C, I)."""
        hidden = torch.baddbmm(self.b1.unsqueeze(1), x, self.w1).tanh_()
        q = torch.baddbmm(self.b2[:, None, None], hidden, self.w2.unsqueeze(-1))
        return hidden, q[..., 0]

    @torch.no_grad()
    def q_values(self, obs: torch.Tensor) -> torch.Tensor:
        """Q of each action, (B, C), for observations (B, M)."""
        obs = check_observation(obs, len(self.previous), self.observation_size, self.previous)
        self._candidates = self.inputs(obs, self.actions.expand(len(obs), -1, -1))
        self._obs = obs
        return self._forward(self._candidates)[1]

    @torch.no_grad()
    def q_at(self, states: torch.Tensor) -> torch.Tensor:
        """Q of each action at G observations per trial, (B, G, M) → (B, G, C), without
        touching the critic's pending choice or its previous frame (single-frame critics
        only: a two-frame critic's Q depends on the frame before)."""
        if self.frames != 1:
            raise ValueError("q_at needs a single-frame critic (frames=1); this one has frames=2")
        states = check_states(states, len(self.previous), self.observation_size).to(self.w1)
        B, G, _ = states.shape
        C = self.num_actions
        x = torch.cat(
            [
                states.unsqueeze(2).expand(-1, -1, C, -1),
                self.actions.expand(B, G, -1, -1),
            ],
            -1,
        )
        return self._forward(x.reshape(B, G * C, -1))[1].reshape(B, G, C)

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
            else trial_mask(mask, B)
        )
        if self.episode_start == "zero":
            self.previous.masked_fill_(mask.unsqueeze(-1), 0.0)
        else:
            obs = first_observation(obs, B, self.observation_size, self.previous)
            self.previous.copy_(torch.where(mask.unsqueeze(-1), obs, self.previous))

    @property
    def parameter_rates(self) -> torch.Tensor:
        """Each parameter's TD rate, in the order of :meth:`q_gradient`: (P,)."""
        hidden = self.w1[0].numel() + self.b1.shape[1]
        output = self.w2.shape[1] + 1
        return torch.cat(
            [
                self.w1.new_full((hidden,), self.hidden_rate),
                self.w1.new_full((output,), self.output_rate),
            ]
        )

    def q_gradient(self, memory: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Q of the inputs ``memory`` (B, I) and its gradient with respect to the weights,
        flattened in the order (w1, b1, w2, b2): (B, P) (for eligibility traces)."""
        hidden, q = self._forward(memory.unsqueeze(1))
        hidden, q = hidden[:, 0], q[:, 0]
        delta = self.w2 * (1 - hidden.square())  # dq / d(hidden pre-activation), (B, H)
        parts = [
            (memory.unsqueeze(-1) * delta.unsqueeze(1)).flatten(1),  # dq/dw1 = x δᵀ
            delta,
            hidden,
            torch.ones_like(q).unsqueeze(-1),
        ]
        return q, torch.cat(parts, -1)

    @torch.no_grad()
    def add_to_parameters(self, step: torch.Tensor) -> None:
        """(w1, b1, w2, b2) ← + step, for a (B, P) step in the order of :meth:`q_gradient`."""
        sizes = [self.w1[0].numel(), self.b1.shape[1], self.w2.shape[1], 1]
        w1, b1, w2, b2 = step.split(sizes, -1)
        self.w1 += w1.view_as(self.w1)
        self.b1 += b1
        self.w2 += w2
        self.b2 += b2[:, 0]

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
