"""The tuning experiment's objectives, rebuilt from a run, and its closed-loop stand-in."""

import json

import torch

from experiments.tune_timeseries import BOUNDS, forecast_stand_in, read_run, task_objective
from timeseries.tuning import LorenzValidTime, NarmaNRMSE
from torch_esn import Reservoir
from torch_esn.tune import Hyperparameters, forecast_loss


def test_forecast_stand_in_runs_closed_loops_of_the_horizon_asked_for():
    objective = task_objective("lorenz", 20, [3, 4])
    assert isinstance(objective, LorenzValidTime) and tuple(objective.seeds) == (3, 4)
    reservoir = Reservoir(3, 20, input_bias=1.0, seed=0, dtype=torch.float64)
    setting = dict(spectral_radius=0.9, leak_rate=0.5, input_scale=0.3, input_bias=0.2, ridge=1e-8)
    hyper = Hyperparameters.from_settings([setting], bounds=BOUNDS)
    series = objective.series[0, : objective.train + 2000]
    for horizon in (5, 400):
        direct = forecast_loss(
            reservoir,
            hyper,
            series,
            train=objective.train,
            washout=objective.washout,
            starts=3,
            horizon=horizon,
        )
        stand_in = forecast_stand_in(objective, 3, horizon)(reservoir, hyper)
        assert torch.equal(stand_in, direct)
    short = forecast_stand_in(objective, 3, 5)(reservoir, hyper)
    assert not torch.equal(short, forecast_stand_in(objective, 3, 400)(reservoir, hyper))


def test_read_run_rebuilds_the_searched_objective(tmp_path):
    path = tmp_path / "run.json"
    config = dict(task="narma10", size=20, seeds=[3, 4])
    path.write_text(json.dumps(dict(config=config, tpe=dict(best=-0.5))))
    run, objective = read_run(str(path))
    assert run["tpe"]["best"] == -0.5
    assert isinstance(objective, NarmaNRMSE) and objective.size == 20
    assert tuple(objective.seeds) == (3, 4)
