r"""Least-squares TD (LSTD-Q(λ), Bradtke & Barto 1996; Lagoudakis & Parr 2003): the TD fixed
point of a linear critic, solved in closed form from windowed sufficient statistics.

For features z̃ = [z, 1] of the actions actually taken (on-policy), per trial,

.. math::

    A = \sum_t w_t\, e_t\,(\tilde z_t - \gamma \tilde z_{t+1})^\top, \qquad
    b = \sum_t w_t\, e_t\, r_{t+1}, \qquad
    e_t = \gamma\lambda\, e_{t-1} + \tilde z_t, \qquad
    (A + \rho D)\,\theta = b

with z̃_{t+1} = 0 on a transition into the goal, e reset at every episode start
(e_t = z̃_t for λ = 0), rows of time-outs and stage restarts left out (w = 0: their next
state is not the episode's), and D the ridge's diagonal (the identity, or n·var(z̃) on
standardised features, as for the finite-horizon regression).

A mixture critic (:class:`~rl.critics.MixtureCritic`, K readouts per trial, ch. 7.3) is the
linear critic θᵀφ of the block features φ(z̃) = e_k ⊗ z̃, z̃ placed in the block of its
gated component k: the same statistics over K·F' columns. The K systems are coupled (a
row's successor may belong to another component), so each trial solves one system of K·F'
unknowns; ``standardize`` then standardises the K·F' block columns, and the K bias columns
are not penalised.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import torch

from torch_esn import checks
from torch_esn.threads import threads

from ..critics.protocol import GatedCritic, LinearReadoutCritic, require
from .exploration import Exploration
from .rows import RowBuffer
from .windowed_fit import WindowedFitTrainer


@dataclass
class TDStatistics:
    """Per-trial sufficient statistics of the LSTD fixed point, additive over row blocks.

    Attributes:
        A: (E, F', F') Σ w e (z̃ − γ z̃')ᵀ. b: (E, F') Σ w e r.
        first, second: (E, F') Σ w z̃ and Σ w z̃², for the standardised ridge.
        count: (E,) Σ w.
    """

    A: torch.Tensor
    b: torch.Tensor
    first: torch.Tensor
    second: torch.Tensor
    count: torch.Tensor

    def __add__(self, other: TDStatistics) -> TDStatistics:
        return TDStatistics(*(x + y for x, y in zip(_fields(self), _fields(other), strict=True)))

    def __sub__(self, other: TDStatistics) -> TDStatistics:
        return TDStatistics(*(x - y for x, y in zip(_fields(self), _fields(other), strict=True)))

    def solve(
        self, ridge: float = 0.0, *, standardize: bool = False, bias: bool = True, blocks: int = 1
    ) -> torch.Tensor:
        """θ (E, F', 1) with (A + ρ D) θ = b. A is not symmetric: a batched LU solve, and
        the minimum-norm least-squares solution where the system is singular. With
        ``bias`` the last column of each of ``blocks`` equal blocks is not penalised."""
        F = self.A.shape[-1]
        if standardize:
            n = self.count.clamp(min=torch.finfo(self.A.dtype).tiny).unsqueeze(-1)
            variance = self.second / n - (self.first / n).square()
            scale = variance.amax(-1, keepdim=True).clamp(min=torch.finfo(self.A.dtype).tiny)
            penalty = n * torch.where(variance <= 1e-12 * scale, 1.0, variance)
        else:
            penalty = torch.ones(self.A.shape[0], F, dtype=self.A.dtype, device=self.A.device)
        if bias:
            penalty.view(*penalty.shape[:-1], blocks, -1)[..., -1] = 0.0
        system = self.A.clone()
        system.diagonal(dim1=-2, dim2=-1).add_(ridge * penalty)
        rhs = self.b.unsqueeze(-1)
        with threads(1 if system.device.type == "cpu" else None):  # same bits on any count
            solution, info = torch.linalg.solve_ex(system, rhs)
            failed = info != 0
            if bool(failed.any()):
                rescue = torch.linalg.lstsq(system[failed].cpu(), rhs[failed].cpu(), driver="gelsd")
                solution[failed] = rescue.solution.to(solution)
        return solution


def _fields(stats: TDStatistics):
    return tuple(getattr(stats, f.name) for f in dataclasses.fields(stats))


def td_statistics(
    z: torch.Tensor,
    next_z: torch.Tensor,
    rewards: torch.Tensor,
    weights: torch.Tensor,
    traces: torch.Tensor,
    gamma: float,
) -> TDStatistics:
    """Statistics of rows (B, T, ·): features z̃, next features z̃' (0 into the goal),
    rewards, row weights and eligibility traces e (B, T, F'). Reductions over T run as
    batched products; ``next_z`` and ``traces`` are overwritten (the caller's scratch)."""
    weighted = traces.mul_(weights.unsqueeze(-1))
    difference = next_z.mul_(-gamma).add_(z)  # z̃ − γ z̃'
    A = weighted.mT @ difference
    b = torch.bmm(rewards.unsqueeze(1), weighted)[:, 0]
    w = weights.unsqueeze(1)
    first = torch.bmm(w, z)[:, 0]
    second = torch.bmm(w, z.square())[:, 0]
    return TDStatistics(A, b, first, second, weights.sum(1))


def eligibility(z: torch.Tensor, starts: torch.Tensor, carry: torch.Tensor, decay: float):
    """Traces e_t = decay · e_{t−1} + z_t for rows z (B, T, F), restarted (e_{t−1} = 0) where
    ``starts`` (B, T) marks an episode's first row; ``carry`` (B, F) is e before row 0."""
    out = torch.empty_like(z)
    multiplier = (~starts).to(z.dtype).mul_(decay).unsqueeze(-1)  # (B, T, 1): 0 at starts
    trace = carry.to(z.dtype)
    for t in range(z.shape[1]):  # one fused op per row: e_t = z_t + m_t e_{t−1}
        trace = torch.addcmul(z[:, t], multiplier[:, t], trace, out=out[:, t])
    return out


class LSTDTrainer(WindowedFitTrainer):
    """LSTD-Q(λ) for a linear critic (:class:`~rl.critics.ESNCritic`): the TD fixed point of
    the behaviour policy's Q over a sliding window, refitted every ``fit_every`` steps.

    Each step records the committed features z(t), the reward, whether the transition
    reached the goal, whether the episode ended, and the random flag. At each fit, every row
    whose successor has been recorded becomes part of one block of :class:`TDStatistics`
    (traces carried across blocks), pushed into a :class:`~torch_esn.WindowedStatistics` of
    ``window`` steps; the readout is the solution of the window's total. Like the
    finite-horizon trainer, ``fit_random`` keeps random-action rows (on-policy: they are the
    behaviour policy's), and ``ridge`` is optionally on standardised features.

    Args:
        gamma: γ. trace_decay: λ ∈ [0, 1] (1: Monte-Carlo returns; 0: one-step TD).
        window, fit_every: steps in the window, and between refits.
        window_shape: ``"sliding"``, or ``"exponential"``: every refit weighs the older
            statistics by λ = 1 − fit_every / window (:class:`torch_esn.DecayingStatistics`).
        ridge, standardize: the ridge ρ on A, on standardised features if asked.
        fit_random: keep the rows of random actions.
    """

    def __init__(
        self,
        env,
        critic,
        exploration: Exploration,
        *,
        gamma: float = 1.0,
        trace_decay: float = 0.0,
        window: int = 50_000,
        fit_every: int = 1000,
        window_shape: str = "sliding",
        ridge: float = 0.0,
        standardize: bool = False,
        fit_random: bool = True,
        seed: int | Sequence[int] = 0,
        writer=None,
        step_threads: int | None = 1,
    ) -> None:
        require(critic, LinearReadoutCritic, "LSTDTrainer")
        gamma = checks.finite_number("gamma", gamma, minimum=0.0, maximum=1.0)
        fit_every = checks.positive_int("fit_every", fit_every)
        ridge = checks.finite_number("ridge", ridge, minimum=0.0)
        super().__init__(env, critic, exploration, seed, writer, step_threads=step_threads)
        if not 0.0 <= float(trace_decay) <= 1.0:
            raise ValueError(f"trace_decay must lie in [0, 1], got {trace_decay!r}")
        self.gamma, self.trace_decay = float(gamma), float(trace_decay)
        self.fit_every, self.ridge, self.standardize = fit_every, ridge, standardize
        self.fit_random = fit_random
        self.window = self._make_window(window, fit_every, window_shape, kind=TDStatistics)
        readout = critic.readout
        self.bias = readout.bias is not None
        dtype, device = readout.weight.dtype, readout.weight.device
        layout = critic.statistics_layout
        if layout.population > 1:
            raise ValueError("LSTDTrainer fits one critic per trial, not a voting population")
        # a mixture critic's K readouts are one linear critic on block features e_k ⊗ z̃
        self.components = layout.components
        if isinstance(critic, GatedCritic) and critic.shrinkage is not None:
            raise ValueError(
                "a MixtureCritic's shrinkage applies to FiniteHorizonTrainer's fits; "
                "LSTDTrainer solves the K components as one system: use shrinkage=None"
            )
        fields = {
            "z": ((critic.num_features,), dtype),
            "reward": ((), dtype),
            "goal": ((), torch.bool),
            "done": ((), torch.bool),
            "random": ((), torch.bool),
            **self._gate_fields(critic, dtype),
        }
        self.buffer = RowBuffer(env.num_envs, fit_every + 1, fields, device)
        F = self.components * (critic.num_features + self.bias)
        self.carry = torch.zeros(env.num_envs, F, dtype=torch.float64, device=device)
        self.carry_ended = torch.ones(env.num_envs, dtype=torch.bool, device=device)

    def _fit(self, step: int | None) -> None:
        ready = self.buffer.len - 1  # the last row waits for its successor
        if ready <= 0:
            return
        rows = {k: v.transpose(0, 1) for k, v in self.buffer.rows().items()}  # (B, T, ·)
        z = rows["z"].to(torch.float64)
        if self.bias:
            z = torch.cat([z, torch.ones_like(z[..., :1])], -1)
        if self.components > 1:
            z = self._block_features(z, rows, ready)
        goal, done = rows["goal"][:, :ready], rows["done"][:, :ready]
        next_z = torch.where(goal.unsqueeze(-1), 0.0, z[:, 1 : ready + 1])
        weights = (~(done & ~goal)).to(z.dtype)  # time-outs and restarts: no target
        if not self.fit_random:
            weights = weights * (~rows["random"][:, :ready]).to(z.dtype)
        starts = torch.cat([self.carry_ended.unsqueeze(1), done[:, :-1]], 1)
        traces = eligibility(z[:, :ready], starts, self.carry, self.gamma * self.trace_decay)
        block = td_statistics(
            z[:, :ready],
            next_z,
            rows["reward"][:, :ready].to(z.dtype),
            weights,
            traces,
            self.gamma,
        )
        self.carry, self.carry_ended = traces[:, -1].clone(), done[:, -1].clone()
        self.window.push(block)
        self.buffer.drop(ready)
        solution = self.window.total.solve(
            self.ridge, standardize=self.standardize, bias=self.bias, blocks=self.components
        )
        if self.components > 1:  # trial b's block k is readout instance b·K + k
            self.critic.readout.set_coefficients(
                solution.reshape(-1, solution.shape[1] // self.components, 1)
            )
            self.critic.count_fit()
        else:
            self.critic.readout.set_coefficients(solution)
        if self.writer is not None and step is not None:
            total = self.window.total
            residual = (total.A @ solution)[..., 0] - total.b  # the fixed-point equation's
            self.writer.add_scalar("train/td_residual", float(residual.norm(dim=-1).mean()), step)

    def _block_features(self, z: torch.Tensor, rows: dict, ready: int) -> torch.Tensor:
        """φ = e_k ⊗ z̃ for the buffered rows z̃ (B, T, F') and their components, (B, T, K·F').
        When the critic's gate is due it is (re)fitted on the block's rows first, every
        buffered row is relabelled, and the window and the carried trace restart (their
        statistics belong to the old partition)."""
        if self.critic.gate_due():
            rows["component"] = self._refit_gate(rows["z"], rows["gate_extra"], ready)
            self.carry.zero_()
            self.carry_ended.fill_(True)
        one_hot = torch.nn.functional.one_hot(rows["component"], self.components).to(z)  # (B, T, K)
        return (one_hot.unsqueeze(-1) * z.unsqueeze(-2)).flatten(-2)

    def _trainer_state(self) -> dict:
        return {
            **super()._trainer_state(),
            "carry": self.carry.clone(),
            "carry_ended": self.carry_ended.clone(),
        }

    def _load_trainer_state(self, state: dict) -> None:
        super()._load_trainer_state(state)
        self.carry = state["carry"].clone()
        self.carry_ended = state["carry_ended"].clone()
