"""Trainers: B independent trials of one critic on one batched environment, at once.

- :class:`SarsaTrainer` — one TD update per step, SARSA(λ) with eligibility traces
  (table, networks, ESN_td);
- :class:`FiniteHorizonTrainer` — windowed regression on finite-horizon returns (ESN_lr);
- :class:`LSTDTrainer` — least-squares TD, LSTD-Q(λ): the TD fixed point in closed form;
- :class:`TrainingLoop` — the loop they share, for writing others;
- :class:`WindowedFitTrainer` — the loop of the two that refit from windows of statistics;
- :class:`Exploration` — ε-greedy exploration with held random actions;
- :class:`ProgressPrinter` — a line of progress every few thousand steps
  (:meth:`TrainingLoop.add_callback`);
- :class:`ReadoutSelection` — a refit kept only if its greedy episode is no longer
  (``FiniteHorizonTrainer(select_readouts=True)``).
"""

from .exploration import Exploration
from .finite_horizon import FiniteHorizonTrainer, finite_horizon_targets
from .loop import TrainingLoop
from .lstd import LSTDTrainer, TDStatistics
from .progress import ProgressPrinter
from .rows import RowBuffer
from .sarsa import SarsaTrainer
from .selection import ReadoutSelection
from .windowed_fit import WindowedFitTrainer

__all__ = [
    "Exploration",
    "FiniteHorizonTrainer",
    "LSTDTrainer",
    "ProgressPrinter",
    "ReadoutSelection",
    "RowBuffer",
    "SarsaTrainer",
    "TDStatistics",
    "TrainingLoop",
    "WindowedFitTrainer",
    "finite_horizon_targets",
]
