"""Policy trees and greedy episodes (thesis ch. 6, Fig. 6.4, 6.7): the action sequences a
trained critic takes from the start state."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .echo_maps import greedy_steps


@dataclass
class PolicyTree:
    """The prefix tree of B action sequences from one start state.

    Attributes:
        depth, parent, action, count: per node (the root, depth 0, is node 0 with parent −1
            and action −1): its step, its parent node, the action that leads to it, and how
            many sequences pass through it.
        leaves: (B,) the node at which each sequence ends.
    """

    depth: torch.Tensor
    parent: torch.Tensor
    action: torch.Tensor
    count: torch.Tensor
    leaves: torch.Tensor

    def branching(self) -> torch.Tensor:
        """Distinct prefixes at each depth, (max depth + 1,): where the policies part."""
        return torch.bincount(self.depth)


def _check_sequences(actions, lengths) -> tuple[torch.Tensor, torch.Tensor]:
    """B action sequences (T, B) and their lengths (B,), all T by default; on the CPU."""
    if not isinstance(actions, torch.Tensor) or actions.dim() != 2:
        raise ValueError("actions must be a (T, B) tensor of action indices")
    T, B = actions.shape
    lengths = torch.full((B,), T) if lengths is None else torch.as_tensor(lengths).long().cpu()
    if lengths.shape != (B,) or bool((lengths < 0).any()) or bool((lengths > T).any()):
        raise ValueError(f"lengths must be (B,) = ({B},) values in [0, {T}]")
    return actions.long().cpu(), lengths


def policy_tree(actions: torch.Tensor, lengths: torch.Tensor | None = None) -> PolicyTree:
    """Build the tree of B action sequences (T, B) (sequence b uses its first
    ``lengths[b]`` actions; all T by default), one depth at a time over all sequences."""
    actions, lengths = _check_sequences(actions, lengths)
    T, B = actions.shape
    C = int(actions.max()) + 1 if actions.numel() else 1
    depth, parent, action, count = [0], [-1], [-1], [B]
    node = torch.zeros(B, dtype=torch.long)  # each sequence's current node
    for t in range(T):
        alive = lengths > t
        if not bool(alive.any()):
            break
        key = node[alive] * C + actions[t, alive]
        keys, inverse, counts = torch.unique(key, return_inverse=True, return_counts=True)
        first = len(depth)
        depth += [t + 1] * len(keys)
        parent += (keys // C).tolist()
        action += (keys % C).tolist()
        count += counts.tolist()
        node[alive] = first + inverse
    return PolicyTree(
        torch.tensor(depth), torch.tensor(parent), torch.tensor(action), torch.tensor(count), node
    )


def action_runs(actions: torch.Tensor, lengths: torch.Tensor | None = None) -> torch.Tensor:
    """How many maximal runs of one repeated action each of B sequences (T, B) is made of,
    over its first ``lengths[b]`` actions (all T by default), (B,); 0 for an empty one.

    A bang-bang swing-up is about a run per half swing: the shortest Acrobot swing-up the
    beam search finds on the semi-implicit integrator (63 steps) is ten runs, ``++++------…``,
    and a policy that takes one half swing more needs eleven."""
    actions, lengths = _check_sequences(actions, lengths)
    T = actions.shape[0]
    inside = torch.arange(1, T)[:, None] < lengths  # (T − 1, B): step t + 1 is in the sequence
    changes = ((actions[1:] != actions[:-1]) & inside).sum(0)
    return torch.where(lengths > 0, changes + 1, 0)


@dataclass
class Episodes:
    """One greedy episode per trial: actions (T, B), the full states they were taken in
    (T, B, S), and each episode's length (B,) (T where it did not end)."""

    actions: torch.Tensor
    states: torch.Tensor
    lengths: torch.Tensor


@torch.no_grad()
def greedy_episodes(critic, env, max_steps: int) -> Episodes:
    """Each trial's greedy episode from a fresh start (``env.reset()``), all trials at
    once, until its goal (or time-out) or ``max_steps``. The critic and the environment are
    moved on: run it after training."""
    if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps <= 0:
        raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
    obs = env.reset()
    critic.reset(None, obs)
    lengths = torch.full((obs.shape[0],), max_steps, device=obs.device)
    running = torch.ones(obs.shape[0], dtype=torch.bool, device=obs.device)
    actions, states = [], []
    for t, (action, _, state, _, _, done) in enumerate(greedy_steps(critic, env, obs, max_steps)):
        actions.append(action)
        states.append(state)
        lengths[done & running] = t + 1
        running &= ~done
        if not bool(running.any()):
            break
    return Episodes(torch.stack(actions).cpu(), torch.stack(states).cpu(), lengths.cpu())
