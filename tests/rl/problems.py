"""Small problems with known answers for the critic and trainer tests."""

import torch

from rl.critics import StatisticsLayout
from rl.envs.base import BatchedEnv


class Corridor(BatchedEnv):
    """A coarse problem with a known optimum: positions 0..9 on a line, actions move
    −1, 0, +1, the goal is position 9. Observed as (x, ẋ) = (−1.2 + 0.1 p, 0) so every
    position is its own TableCritic cell. Optimal steps to goal from p: 9 − p."""

    state_size = 2

    def _initial_state(self, mask):
        p = (self.rng.uniform(mask, self.dtype) * 9).floor()
        return torch.stack([p, torch.zeros_like(p)], -1)

    def advance(self, state, force):
        p = (state[:, 0] + force).clamp(0, 9)
        return torch.stack([p, state[:, 1]], -1)

    def at_goal(self, state):
        return state[:, 0] >= 9

    @property
    def observation(self):
        return torch.stack([-1.2 + 0.1 * self.full_state[:, 0], self.full_state[:, 1]], -1)


class Ring(BatchedEnv):
    """Positions 0..L−1 on a ring; C actions move by their value; observations are M
    features of the position (its cosine and sine and their harmonics), so critics can be
    built with any number of actions and any observation size. Goal: position 0."""

    state_size = 1

    def __init__(self, num_envs, *, actions=(-1.0, 0.0, 1.0), size=7, features=2, **kw):
        self.action_values, self.size, self.features = tuple(actions), size, features
        super().__init__(num_envs, **kw)

    def _initial_state(self, mask):
        return (self.rng.uniform(mask, self.dtype) * (self.size - 1)).floor().add(1).unsqueeze(-1)

    def advance(self, state, force):
        return torch.remainder(state + force.unsqueeze(-1).round(), self.size)

    def at_goal(self, state):
        return state[:, 0] == 0

    @property
    def observation(self):
        angle = 2 * torch.pi * self.full_state / self.size
        harmonics = [f(k * angle) for k in range(1, self.features) for f in (torch.cos, torch.sin)]
        return torch.cat([torch.cos(angle), torch.sin(angle), *harmonics], -1)[:, : self.features]


class Line(BatchedEnv):
    """Positions on a line, every episode starting at ``start``; actions move −1, 0, +1;
    the goal is position ``goal``. Observed as (x, ẋ) = (−1.2 + 0.1 p, 0), one TableCritic
    cell per position."""

    state_size = 2

    def __init__(self, num_envs, *, start=6, goal=9, **kw):
        self.start, self.goal = start, goal
        super().__init__(num_envs, **kw)

    def _initial_state(self, mask):
        return torch.tensor([float(self.start), 0.0], dtype=self.dtype).expand(self.num_envs, 2)

    def advance(self, state, force):
        return torch.stack([(state[:, 0] + force).clamp(0, self.goal), state[:, 1]], -1)

    def at_goal(self, state):
        return state[:, 0] >= self.goal

    @property
    def observation(self):
        return torch.stack([-1.2 + 0.1 * self.full_state[:, 0], self.full_state[:, 1]], -1)


class RandomMDP(BatchedEnv):
    """S states and C actions with random transition probabilities (fixed by ``layout``),
    including a terminal goal; reward −1 per step, 0 into the goal. Observed as the state
    index (B, 1); episodes start uniformly."""

    state_size = 1

    def __init__(self, num_envs, *, states=4, actions=2, layout=0, **kw):
        self.S, self.action_values = states, tuple(float(a) for a in range(actions))
        g = torch.Generator().manual_seed(layout)
        weights = torch.rand(states, actions, states + 1, generator=g, dtype=torch.float64)
        weights[..., -1] += 0.3  # reach the goal now and then
        self.P = weights / weights.sum(-1, keepdim=True)  # (S, C, S + 1); last: the goal
        super().__init__(num_envs, **kw)

    def _initial_state(self, mask):
        return (self.rng.uniform(mask, self.dtype) * self.S).floor().clamp(max=self.S - 1)[:, None]

    def advance(self, state, force):
        s, a = state[:, 0].long(), force.long()
        cumulative = self.P[s, a].cumsum(-1)
        u = self.rng.uniform(dtype=torch.float64).unsqueeze(-1)
        nxt = (u > cumulative).sum(-1).clamp(max=self.S)
        return nxt.to(self.dtype).unsqueeze(-1)

    def at_goal(self, state):
        return state[:, 0] >= self.S

    @property
    def observation(self):
        return self.full_state.clamp(max=self.S - 1)


class OneHotCritic(torch.nn.Module):
    """A linear critic over one-hot (s, a) features, for the exact LSTD tests: a user's own
    critic implementing rl.critics.LinearReadoutCritic."""

    statistics_layout = StatisticsLayout()

    def __init__(self, trials, states, actions):
        super().__init__()
        from torch_esn import Readout

        self.S, self.num_actions = states, actions
        self.readout = Readout(
            states * actions, 1, bias=False, instances=trials, dtype=torch.float64
        )

    @property
    def num_features(self):
        return self.S * self.num_actions

    def q_values(self, obs):
        s = obs[:, 0].long()
        self._z = torch.nn.functional.one_hot(
            s.unsqueeze(1) * self.num_actions + torch.arange(self.num_actions), self.num_features
        ).double()  # (B, C, F)
        return torch.bmm(self._z, self.readout.weight.mT)[..., 0]

    def commit(self, action):
        return self._z[torch.arange(len(action)), action]

    def reset(self, mask=None, obs=None):
        pass

    def fit_readout(self, statistics, *, ridge=None, standardize=False):
        self.readout.fit_statistics(statistics, ridge=ridge, standardize=standardize)


def near_goal_trainer(critic, trials: int, seed: int, **kwargs):
    """ESN_lr on position-only Mountain Car with a near goal (x ≥ −0.2: goals within a few
    thousand steps), small windows and fits every 500 steps; ``kwargs`` override."""
    from rl.envs import MountainCar
    from rl.trainers import Exploration, FiniteHorizonTrainer

    settings = dict(horizon=20, window=2000, fit_every=500, ridge=1e-3, standardize=True)
    return FiniteHorizonTrainer(
        MountainCar(trials, seed=seed, observe="position", x_goal=-0.2),
        critic,
        Exploration(lambda s: 0.3, hold=3),
        seed=seed,
        **{**settings, **kwargs},
    )
