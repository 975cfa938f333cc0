"""ESNCritic: an echo state network per trial, Q read out of the tentative next echo state
(thesis ch. 5, Algorithm 3)."""

from __future__ import annotations

import torch

from torch_esn import Readout

from .echo import EchoStateFeatures
from .protocol import StatisticsLayout


class ESNCritic(EchoStateFeatures):
    """An echo state network per trial, Q read out of the tentative next echo state.

    Q for each candidate action is a linear readout, Q = wᵀz + c, of the features z of the
    echo state that action would produce (:class:`~rl.critics.echo.EchoStateFeatures`: the
    reservoir, its inputs and features, episode starts); :meth:`commit` keeps the chosen
    one (Algorithm 3). The readout of trial b is readout instance b. It is fitted in closed
    form (ESN_lr: :class:`~rl.trainers.FiniteHorizonTrainer`; LSTD-Q:
    :class:`~rl.trainers.LSTDTrainer`) or by TD steps (ESN_td:
    :class:`~rl.trainers.SarsaTrainer`): it implements :class:`~rl.critics.TDCritic`,
    :class:`~rl.critics.LinearReadoutCritic` and :class:`~rl.critics.EchoStateCritic`.

    Args: those of :class:`~rl.critics.echo.EchoStateFeatures`.
    """

    statistics_layout = StatisticsLayout()

    def __init__(self, num_trials: int, hidden_size: int = 100, **kwargs) -> None:
        super().__init__(num_trials, hidden_size, **kwargs)
        like = self.h
        self.readout = Readout(
            self.num_features, 1, instances=num_trials, dtype=like.dtype, device=like.device
        )

    def q_of(self, z: torch.Tensor) -> torch.Tensor:
        """Q of features z (B, C, F) → (B, C), trial b read by readout b (no checks: the
        critic built z itself)."""
        readout = self.readout
        if readout.bias is None:
            return torch.bmm(z, readout.weight.mT)[..., 0]
        return torch.baddbmm(readout.bias.unsqueeze(1), z, readout.weight.mT)[..., 0]

    @torch.no_grad()
    def fit_readout(
        self, statistics, *, ridge: float | None = None, standardize: bool = False
    ) -> None:
        """Fit every trial's readout from its :class:`torch_esn.RidgeStatistics` (B
        instances) (:meth:`torch_esn.Readout.fit_statistics`)."""
        self.readout.fit_statistics(statistics, ridge=ridge, standardize=standardize)

    parameter_rates = 1.0  # every parameter steps at the trainer's rate

    def q_gradient(self, memory: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Q of the features ``memory`` (B, F) and its gradient with respect to the readout,
        [z, 1] (B, F + 1) (for eligibility traces)."""
        q = self.q_of(memory.unsqueeze(1))[:, 0]
        if self.readout.bias is None:
            return q, memory
        return q, torch.cat([memory, torch.ones_like(memory[:, :1])], -1)

    @torch.no_grad()
    def add_to_parameters(self, step: torch.Tensor) -> None:
        """W ← W + step[:, :F], c ← c + step[:, F] for a (B, F + 1) step."""
        F = self.num_features
        self.readout.weight += step[:, :F].unsqueeze(1)
        if self.readout.bias is not None:
            self.readout.bias += step[:, F:]

    @torch.no_grad()
    def update(self, memory, target, rate: float, mask=None) -> torch.Tensor:
        """ESN_td: one TD-error gradient step of the readout on the masked trials,
        W ← W + rate (target − Q) z, c ← c + rate (target − Q), for the features z
        (``memory``, (B, F)) of the chosen actions; returns the TD errors (B,)."""
        readout = self.readout
        error = target - self.q_of(memory.unsqueeze(1))[:, 0]
        step = rate * (error if mask is None else torch.where(mask, error, 0.0))
        readout.weight += (step.unsqueeze(-1) * memory).unsqueeze(1)  # (B, 1, F)
        if readout.bias is not None:
            readout.bias += step.unsqueeze(-1)
        return error
