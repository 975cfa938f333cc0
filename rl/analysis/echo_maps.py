"""Echo-state maps (thesis ch. 5.4, Fig. 5.6): what a critic's echo states encode of the
true state along greedy rollouts."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..critics.protocol import EchoStateCritic


@dataclass
class GreedyRollout:
    """What a critic saw and did on greedy steps: echo states (T, B, N), the environment's
    full states (T, B, S) at the same steps, the actions (T, B) and their Q values (T, B)
    (None where not recorded)."""

    echo_states: torch.Tensor
    states: torch.Tensor
    actions: torch.Tensor
    values: torch.Tensor | None = None


def greedy_steps(critic, env, obs: torch.Tensor, steps: int, echo: bool = False):
    """Greedy steps (ties to the lowest index) from ``obs``, restarting finished episodes
    (environment and critic); yields per step the action (B,), its Q (B,), the full state
    it was taken in (B, S), the echo state after the choice (B, N) if ``echo`` (else None),
    whether the step reached the goal (B,) and whether the episode ended (B,). At each
    yield, the finished trials' ``env.full_state`` is already their next start."""
    for _ in range(steps):
        values = critic.q_values(obs)
        action = values.argmax(-1)
        q = values.gather(-1, action.unsqueeze(-1))[:, 0]
        critic.commit(action)
        state = env.full_state.clone()
        h = critic.echo_state.clone() if echo else None
        obs, _, terminated, truncated, _ = env.step(action)
        done = terminated | truncated
        if bool(done.any()):
            obs = env.reset(done)
            critic.reset(done, obs)
        yield action, q, state, h, terminated, done


@torch.no_grad()
def greedy_rollout(critic, env, steps: int) -> GreedyRollout:
    """Run ``critic``'s greedy policy (ε = 0, ties to the lowest index) on ``env`` for
    ``steps`` steps from the current state, resetting finished episodes, and record the
    echo state after each choice (the critic's ``echo_state``) beside the true state it was
    formed in. The rollout moves the critic and the environment on: run it after
    training."""
    if not isinstance(critic, EchoStateCritic):
        raise TypeError(
            f"{type(critic).__name__} has no echo state (rl.critics.EchoStateCritic: an "
            "ESNCritic has)"
        )
    if isinstance(steps, bool) or not isinstance(steps, int) or steps <= 0:
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    echo, states, actions, values = [], [], [], []
    steps = greedy_steps(critic, env, env.observation, steps, echo=True)
    for action, q, state, h, _, _ in steps:
        states.append(state)
        echo.append(h)
        actions.append(action)
        values.append(q)
    return GreedyRollout(*(torch.stack(v) for v in (echo, states, actions, values)))


def explained_by_clusters(values: torch.Tensor, labels: torch.Tensor, clusters: int):
    """Per trial, the fraction of the variance of ``values`` (T, B) that the cluster means
    explain (1 − within-cluster / total sum of squares), for labels (T, B) in [0, K)."""
    values = values.double()
    onehot = torch.nn.functional.one_hot(labels.long(), clusters).double()  # (T, B, K)
    counts = onehot.sum(0)  # (B, K)
    means = (onehot * values.unsqueeze(-1)).sum(0) / counts.clamp(min=1)
    fitted = (onehot * means).sum(-1)  # (T, B)
    within = ((values - fitted) ** 2).sum(0)
    total = ((values - values.mean(0)) ** 2).sum(0)
    return 1 - within / total.clamp(min=torch.finfo(torch.float64).tiny)


@dataclass
class EchoStateMap:
    """K-means clusters of each trial's echo states (Fig. 5.6) and what they encode.

    Attributes:
        labels: (T, B) cluster of each visited echo state.
        explained: (B, S) fraction of each true state variable's variance (x, ẋ for the
            car) that the clusters explain: the echo states encode a variable the
            observation lacks when its fraction is high.
    """

    labels: torch.Tensor
    explained: torch.Tensor


def echo_state_map(rollout: GreedyRollout, clusters: int = 20, *, seed: int = 0) -> EchoStateMap:
    """Cluster every trial's echo states with K-means (``torch_esn.KMeansGate``, K = 20 as
    in ch. 5.4, all trials as one batched fit) and measure what the clusters encode."""
    from torch_esn import KMeansGate

    _, B, N = rollout.echo_states.shape
    gate = KMeansGate(
        clusters,
        N,
        instances=B,
        n_init=3,
        seed=seed,
        dtype=rollout.echo_states.dtype,
        device=rollout.echo_states.device,
    )
    gate.fit(rollout.echo_states.transpose(0, 1))
    labels = gate.predict(rollout.echo_states.transpose(0, 1)).mT  # (T, B)
    explained = torch.stack(
        [
            explained_by_clusters(rollout.states[..., s], labels, clusters)
            for s in range(rollout.states.shape[-1])
        ],
        -1,
    )
    return EchoStateMap(labels, explained)
