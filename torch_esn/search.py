r"""Batched hyperparameter search on Optuna: E settings evaluated as one batched model.

A reservoir holds ``instances=E`` independent reservoirs with coefficients per instance, so
E hyperparameter settings cost about one run. :func:`batched_search` asks Optuna for E
trials at a time, hands their parameters to an objective that evaluates them together, and
tells Optuna the E results. Studies live in any Optuna storage, so several processes (or
machines sharing a file system or a database) can work on one study by name:

.. code-block:: python

    storage = journal_storage("search.log")  # a file every process can open
    study = batched_search(objective, suggest, trials=200, batch=20, storage=storage,
                           study_name="mackey-glass")

Long objectives report intermediate values through the ``report`` callback they receive,
which returns the trials Optuna's pruner stops (they are told as pruned).

Optuna is the optional ``search`` extra (``pip install torch-esn[search]``); it is imported
only when a function here is called.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import torch

Params = dict[str, Any]
Objective = Callable[[list[Params], Callable[[int, Sequence[float]], list[bool]]], Sequence[float]]


def _optuna():
    try:
        import optuna
    except ImportError:  # pragma: no cover - exercised only without the extra
        raise ImportError(
            "hyperparameter search needs Optuna: pip install 'torch-esn[search]'"
        ) from None
    return optuna


def journal_storage(path: str):
    """An Optuna journal storage in the file ``path``: processes on one machine, or on
    machines sharing the file system, join the same studies through it."""
    optuna = _optuna()
    from optuna.storages.journal import JournalFileBackend

    return optuna.storages.JournalStorage(JournalFileBackend(str(path)))


def batched_search(
    objective: Objective,
    suggest: Callable[[Any], Params],
    *,
    trials: int,
    batch: int,
    study=None,
    study_name: str | None = None,
    storage=None,
    direction: str = "minimize",
    sampler=None,
    pruner=None,
    seed: int | None = None,
):
    """Run ``trials`` evaluations, ``batch`` at a time; returns the Optuna study.

    Args:
        objective: ``objective(params, report) -> values``: ``params`` is a list of E dicts
            (one per trial of the batch), ``values`` E numbers (NaN or inf count as failed).
            ``report(step, values)`` sends E intermediate values to the pruner and returns
            E flags, True for the trials it stopped (the objective may skip them).
        suggest: ``suggest(trial) -> dict``, Optuna's ``trial.suggest_*`` calls.
        trials: evaluations to run in this call (a shared study may hold more).
        batch: E, evaluations per batch.
        study: an existing study; else one is created (or loaded, by ``study_name``, from
            ``storage``) with ``direction``, ``sampler`` (default TPE seeded by ``seed``)
            and ``pruner``.
    """
    optuna = _optuna()
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise ValueError(f"trials must be a positive integer, got {trials!r}")
    if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
        raise ValueError(f"batch must be a positive integer, got {batch!r}")
    if study is None:
        study = optuna.create_study(
            study_name=study_name,
            storage=storage,
            direction=direction,
            sampler=sampler or optuna.samplers.TPESampler(seed=seed),
            pruner=pruner,
            load_if_exists=study_name is not None,
        )
    done = 0
    while done < trials:
        asked = [study.ask() for _ in range(min(batch, trials - done))]
        told: set[int] = set()
        try:
            params = [suggest(trial) for trial in asked]
            report = _Reporter(asked)
            values = list(objective(params, report))
            if len(values) != len(asked):
                raise ValueError(
                    f"the objective returned {len(values)} values for {len(asked)} trials"
                )
            for i, (trial, value, stopped) in enumerate(
                zip(asked, values, report.pruned, strict=True)
            ):
                value = _number(value)
                if stopped:
                    study.tell(trial, state=optuna.trial.TrialState.PRUNED)
                elif math.isfinite(value):
                    study.tell(trial, value)
                else:
                    study.tell(trial, state=optuna.trial.TrialState.FAIL)
                told.add(i)
        finally:  # an error or an interrupt: the batch's other trials failed, not running
            for i, trial in enumerate(asked):
                if i not in told:
                    study.tell(trial, state=optuna.trial.TrialState.FAIL)
        done += len(asked)
    return study


def _number(value) -> float:
    """An objective's value as a float (NaN, a clear error for what is not a number)."""
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"the objective must return numbers, got {value!r}") from None


class _Reporter:
    """The ``report`` callback of one batch: intermediate values to Optuna's pruner."""

    def __init__(self, trials) -> None:
        self.trials, self.pruned = trials, [False] * len(trials)

    def __call__(self, step: int, values: Sequence[float]) -> list[bool]:
        for i, (trial, value) in enumerate(zip(self.trials, values, strict=True)):
            if not self.pruned[i] and math.isfinite(float(value)):
                trial.report(float(value), step)
                self.pruned[i] = trial.should_prune()
        return list(self.pruned)


def per_instance(params: list[Params], name: str) -> list[float]:
    """The values of one hyperparameter across a batch, for a per-instance argument
    (``Reservoir(..., leak_rate=per_instance(params, "leak_rate"))``)."""
    return [float(p[name]) for p in params]


def ridge_path(stats, ridges: Sequence[float], **solve_kwargs) -> torch.Tensor:
    """Coefficients (E, F', O) with instance e solved at its own ridge ``ridges[e]``, from
    one set of statistics (:class:`~torch_esn.RidgeStatistics`): each distinct value is
    solved once for all instances, and each instance keeps its own."""
    ridges = [float(r) for r in ridges]
    instances = stats.count.shape[0]
    if len(ridges) != instances:
        raise ValueError(
            f"ridges must hold one ridge per instance ({instances}), got {len(ridges)}"
        )
    distinct = sorted(set(ridges))
    solutions = stats.solve(distinct, **solve_kwargs)  # (L, E, F', O)
    pick = torch.tensor([distinct.index(r) for r in ridges], device=solutions.device)
    return solutions[pick, torch.arange(len(ridges), device=solutions.device)]
