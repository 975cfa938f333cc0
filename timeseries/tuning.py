"""Batched objectives for hyperparameter search (:mod:`torch_esn.search`) on the thesis's
time-series benchmarks — Mackey-Glass NRMSE84 and the Lorenz valid time — and on NARMA-10.

Each objective takes a batch of E settings — spectral radius, leak rate, input scale,
input bias and ridge per setting — builds *one* reservoir module holding E·R reservoirs
(each setting on R reservoir seeds, the same R draws for every setting), fits every readout
at its own ridge from one pass of statistics, and returns one score per setting (the mean
over the R seeds). A batch of E costs about one run of E·R reservoirs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from torch_esn import ESN, EmbellishedState, Reservoir, RidgeStatistics
from torch_esn.search import ridge_path

from .evaluation import nrmse84, valid_time

HYPERPARAMETERS = ("spectral_radius", "leak_rate", "input_scale", "input_bias", "ridge")


def suggest_reservoir(
    trial,
    *,
    radius=(0.5, 1.3),
    leak=(0.1, 1.0),
    scale=(0.05, 2.0),
    bias=(0.0, 2.0),
    ridge=(1e-12, 1e-3),
) -> dict:
    """Optuna suggestions for the five hyperparameters (the ridge and input scale on a log
    scale). Pass to :func:`torch_esn.search.batched_search` as ``suggest``."""
    return {
        "spectral_radius": trial.suggest_float("spectral_radius", *radius),
        "leak_rate": trial.suggest_float("leak_rate", *leak),
        "input_scale": trial.suggest_float("input_scale", *scale, log=True),
        "input_bias": trial.suggest_float("input_bias", *bias),
        "ridge": trial.suggest_float("ridge", *ridge, log=True),
    }


@dataclass
class ReservoirObjective:
    """What every batched objective shares: the reservoir family and its seeds.

    Attributes:
        size: N. density: of the recurrent weights (default ~10 connections per unit).
        seeds: the R reservoir draws each setting is evaluated on.
        squares: readout features [u, x, u², x²] instead of [u, x].
    """

    size: int
    seeds: Sequence[int] = (0,)
    density: float | None = None
    squares: bool = False
    input_size: int = 1

    def reservoir(self, params: list[dict]) -> Reservoir:
        """E·R reservoirs, setting-major: instance e·R + r is setting e on seed r."""
        R = len(self.seeds)

        def each(name):
            return [float(p[name]) for p in params for _ in range(R)]

        return Reservoir(
            self.input_size,
            self.size,
            spectral_radius=each("spectral_radius"),
            leak_rate=each("leak_rate"),
            input_scale=each("input_scale"),
            input_bias=each("input_bias"),
            density=self.density or min(1.0, 10 / self.size),
            instances=len(params) * R,
            seed=[int(s) for _ in params for s in self.seeds],
            dtype=torch.float64,
        )

    def fitted_esn(self, params, series: torch.Tensor, washout: int) -> ESN:
        """The ESN of every instance fitted one step ahead on ``series`` (1, T, F), each
        readout at its setting's ridge."""
        reservoir = self.reservoir(params)
        esn = ESN(reservoir, series.shape[-1], features=EmbellishedState(squares=self.squares))
        E = reservoir.instances
        u, y = series[:, :-1].expand(E, -1, -1), series[:, 1:].expand(E, -1, -1)
        with torch.no_grad():
            z, _, _ = esn.states(u)
        stats = RidgeStatistics.from_data(z[:, washout:], y[:, washout:], instances=E)
        ridges = [float(p["ridge"]) for p in params for _ in self.seeds]
        esn.readout.set_coefficients(ridge_path(stats, ridges))
        return esn

    def per_setting(self, scores: torch.Tensor) -> list[float]:
        """(E·R,) scores → the mean over seeds per setting; non-finite stays non-finite."""
        return scores.view(-1, len(self.seeds)).mean(-1).tolist()


@dataclass
class MackeyGlassNRMSE84(ReservoirObjective):
    """log10 NRMSE84 (Jaeger & Haas 2004) on Mackey-Glass: fit on the first ``train``
    steps of ``series`` (washout 1000), then ``blocks`` runs of 1000 teacher-forced and 84
    free steps from the rest."""

    series: torch.Tensor | None = None
    train: int = 3000
    washout: int = 1000
    blocks: int = 50
    stride: int = 200

    def __call__(self, params: list[dict], report=None) -> list[float]:
        series = self.series
        esn = self.fitted_esn(params, series[:, : self.train + 1], self.washout)
        error = nrmse84(esn, series[:, self.train + 1 :], blocks=self.blocks, stride=self.stride)
        return self.per_setting(torch.log10(error))


@dataclass
class LorenzValidTime(ReservoirObjective):
    """Minus the mean valid time (Lyapunov times, normalised error f = 0.4) of closed-loop
    Lorenz forecasts from ``starts`` test starts after fitting on ``train`` steps.

    ``series`` is (1, T, 3) standardised; the test starts lie in the part after training,
    each warmed up by ``warmup`` teacher-forced steps and forecast for ``horizon`` steps.
    ``report`` gets the running score after each start (for pruning)."""

    series: torch.Tensor | None = None
    train: int = 5000
    washout: int = 200
    starts: int = 10
    warmup: int = 500
    horizon: int = 2000
    dt: float = 0.01
    lyapunov_exponent: float = 0.9056

    def __call__(self, params: list[dict], report=None) -> list[float]:
        series = self.series
        esn = self.fitted_esn(params, series[:, : self.train + 1], self.washout)
        E = esn.reservoir.instances
        test = series[0, self.train + 1 :]
        span = self.warmup + self.horizon + 1
        offsets = torch.linspace(0, len(test) - span, self.starts).long().tolist()
        times = torch.zeros(E, dtype=torch.float64)
        for k, offset in enumerate(offsets):
            segment = test[offset : offset + span].expand(E, -1, -1)
            state = esn.warm_up(segment[:, : self.warmup + 1])
            forecast, _ = esn.run(state, self.horizon)
            truth = segment[:, self.warmup + 1 :]
            vt = valid_time(forecast, truth, dt=self.dt, lyapunov_exponent=self.lyapunov_exponent)
            times += torch.nan_to_num(vt, nan=0.0)
            if report is not None:
                report(k, [-v for v in self.per_setting(times / (k + 1))])
        return [-v for v in self.per_setting(times / len(offsets))]


@dataclass
class NarmaNRMSE(ReservoirObjective):
    """log10 validation NRMSE of a one-step readout on an input-output task such as NARMA-10:
    ``inputs`` u (1, T, M) and ``targets`` y (1, T, O), aligned (row t's target is read from
    the state after u(t)); fitted on rows ``washout … train``, scored on rows ``train …``,
    whose states continue from the training ones, as :func:`torch_esn.tune.readout_loss`
    (whose NMSE per instance is this NRMSE squared; over the R seeds this score averages the
    log10 NRMSE, that loss the NMSE)."""

    inputs: torch.Tensor | None = None
    targets: torch.Tensor | None = None
    train: int = 3000
    washout: int = 200

    def __post_init__(self) -> None:
        for name in ("inputs", "targets"):
            value = getattr(self, name)
            if not isinstance(value, torch.Tensor) or value.ndim != 3 or value.shape[0] != 1:
                raise ValueError(f"{name} must be a tensor of shape (1, T, ·), got {value!r:.80}")
        T = self.inputs.shape[1]
        if self.targets.shape[1] != T:
            raise ValueError(f"targets have {self.targets.shape[1]} rows but inputs {T}")
        if self.inputs.shape[2] != self.input_size:
            raise ValueError(
                f"inputs have {self.inputs.shape[2]} channels but input_size={self.input_size}"
            )
        if not 0 <= self.washout < self.train < T - 1:
            raise ValueError(
                f"need 0 <= washout < train < T - 1 (fit rows and at least 2 validation rows),"
                f" got washout={self.washout}, train={self.train}, T={T}"
            )

    def predictions(self, params: list[dict]) -> torch.Tensor:
        """The validation predictions (E·R, T − train, O) of every instance."""
        reservoir = self.reservoir(params)
        E = reservoir.instances
        features = EmbellishedState(squares=self.squares)
        u = self.inputs.to(torch.float64).expand(E, -1, -1)
        y = self.targets.to(torch.float64).expand(E, -1, -1)
        with torch.no_grad():
            x, _ = reservoir(u)
            z = features(u, x)
        fit = slice(self.washout, self.train)
        stats = RidgeStatistics.from_data(z[:, fit], y[:, fit], instances=E)
        ridges = [float(p["ridge"]) for p in params for _ in self.seeds]
        coefficients = ridge_path(stats, ridges)  # (E, F + 1, O), the bias row last
        rows = z[:, self.train :]
        return rows @ coefficients[:, :-1] + coefficients[:, -1:]

    def nrmse(self, params: list[dict]) -> torch.Tensor:
        """The validation NRMSE (E·R,) of every instance (setting-major)."""
        truth = self.targets[:, self.train :].to(torch.float64)
        error = (self.predictions(params) - truth).square().mean((1, 2))
        return (error / truth.var()).sqrt()  # the spread as readout_loss takes it

    def __call__(self, params: list[dict], report=None) -> list[float]:
        return self.per_setting(torch.log10(self.nrmse(params)))


def best_settings(study) -> dict:
    """The best trial's parameters, in the names :func:`suggest_reservoir` uses."""
    return {name: study.best_trial.params[name] for name in HYPERPARAMETERS}
