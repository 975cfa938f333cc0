"""Batched hyperparameter search on Optuna (the optional ``search`` extra)."""

import subprocess
import sys
from pathlib import Path

import pytest
import torch

optuna = pytest.importorskip("optuna")

from timeseries import mackey_glass  # noqa: E402
from timeseries.tuning import MackeyGlassNRMSE84, suggest_reservoir  # noqa: E402
from torch_esn.search import batched_search, journal_storage  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SETTINGS = [
    dict(spectral_radius=0.8, leak_rate=1.0, input_scale=1.0, input_bias=0.2, ridge=1e-9),
    dict(spectral_radius=0.95, leak_rate=0.6, input_scale=0.3, input_bias=0.5, ridge=1e-7),
    dict(spectral_radius=0.6, leak_rate=0.9, input_scale=0.1, input_bias=1.0, ridge=1e-10),
]


def small_objective():
    series = torch.tanh(mackey_glass(3000, subsample=10, transient=300) - 1.0)
    return MackeyGlassNRMSE84(
        size=40, seeds=(3, 4), series=series, train=1000, washout=200, blocks=5, stride=200
    )


def test_a_batched_evaluation_equals_one_evaluation_per_setting():
    objective = small_objective()
    batched = objective(SETTINGS)
    singles = [objective([setting])[0] for setting in SETTINGS]
    torch.testing.assert_close(torch.tensor(batched), torch.tensor(singles), rtol=0, atol=1e-9)
    assert len({round(v, 6) for v in batched}) == 3  # three different settings, three scores


def test_batched_search_asks_and_tells_in_batches_and_prunes():
    calls = []

    def objective(params, report):
        calls.append(len(params))
        values = [(p["x"] - 0.3) ** 2 for p in params]
        stopped = report(0, values)
        return [float("nan") if s else v for s, v in zip(stopped, values, strict=True)]

    study = batched_search(
        objective, lambda t: {"x": t.suggest_float("x", 0, 1)}, trials=25, batch=10, seed=0
    )
    assert calls == [10, 10, 5] and len(study.trials) == 25
    assert abs(study.best_params["x"] - 0.3) < 0.2
    pruning = batched_search(
        objective,
        lambda t: {"x": t.suggest_float("x", 0, 1)},
        trials=40,
        batch=10,
        seed=0,
        pruner=optuna.pruners.ThresholdPruner(upper=0.05),
    )
    states = {t.state for t in pruning.trials}
    assert optuna.trial.TrialState.PRUNED in states


SCRIPT = """
import sys
from torch_esn.search import batched_search, journal_storage
storage = journal_storage(sys.argv[1])
def objective(params, report):
    return [(p["x"] - 0.5) ** 2 for p in params]
batched_search(objective, lambda t: {"x": t.suggest_float("x", 0, 1)}, trials=6, batch=3,
               storage=storage, study_name="shared", seed=int(sys.argv[2]))
"""


def test_two_processes_share_one_study_through_a_journal_file(tmp_path):
    journal = tmp_path / "search.log"
    processes = [
        subprocess.Popen([sys.executable, "-c", SCRIPT, str(journal), str(seed)], cwd=ROOT)
        for seed in (1, 2)
    ]
    assert all(p.wait(timeout=120) == 0 for p in processes)
    study = optuna.load_study(study_name="shared", storage=journal_storage(journal))
    assert len(study.trials) == 12  # each process saw the other's six


def test_suggest_reservoir_names_the_five_hyperparameters():
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    params = suggest_reservoir(study.ask())
    assert set(params) == {"spectral_radius", "leak_rate", "input_scale", "input_bias", "ridge"}


@pytest.mark.parametrize(
    "failure, raised",
    [
        (RuntimeError("boom"), RuntimeError),
        (KeyboardInterrupt(), KeyboardInterrupt),
        ("not a number", ValueError),
        ("suggest", RuntimeError),
    ],
)
def test_a_batch_that_fails_leaves_no_trial_running(failure, raised):
    """An objective that raises, an interrupt in batch 3, a non-numeric value or a suggest
    that raises: every trial asked is told (the failed batch's as FAIL), so a resumed
    study holds no trial RUNNING forever."""
    batches = []

    def suggest(trial):
        if failure == "suggest" and len(batches) == 2 and trial.number % 3 == 1:
            raise RuntimeError("suggest failed")
        return {"x": trial.suggest_float("x", 0, 1)}

    def objective(params, report):
        batches.append(len(params))
        if len(batches) == 3:
            if isinstance(failure, BaseException):
                raise failure
            if failure == "not a number":
                return [0.5, "nan?", 0.5]
        return [p["x"] for p in params]

    study = optuna.create_study(sampler=optuna.samplers.TPESampler(seed=0))
    with pytest.raises(raised):
        batched_search(objective, suggest, trials=12, batch=3, study=study)
    states = [t.state for t in study.trials]
    assert optuna.trial.TrialState.RUNNING not in states
    complete = states.count(optuna.trial.TrialState.COMPLETE)
    failed = states.count(optuna.trial.TrialState.FAIL)
    assert (complete, failed) == ((7, 2) if failure == "not a number" else (6, 3))
