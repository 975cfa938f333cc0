"""Hypergradients against central finite differences; the tuned update against the
library's reservoir; the readout against scikit-learn; projected descent."""

import math

import numpy as np
import pytest
import torch
from sklearn.linear_model import Ridge

from torch_esn import Reservoir
from torch_esn.tune import (
    LOG_SCALED,
    TUNABLE,
    Hyperparameters,
    TunedUpdate,
    descend,
    forecast_loss,
    harvest,
    readout_loss,
    ridge_readout,
    search_and_refine,
)

START = dict(
    spectral_radius=[0.8, 1.1],
    leak_rate=[0.6, 0.9],
    input_scale=[0.5, 1.3],
    input_bias=[0.3, -0.4],
    ridge=[1e-4, 1e-3],
)


def reservoir(instances=2, size=20, seed=3):
    return Reservoir(1, size, input_bias=1.0, instances=instances, seed=seed, dtype=torch.float64)


def sine_series(length=260):
    t = torch.arange(length, dtype=torch.float64)
    return (torch.sin(0.21 * t) * torch.cos(0.037 * t)).unsqueeze(-1)


def forecast(r, h):
    return forecast_loss(r, h, sine_series(), train=150, washout=20, starts=4, horizon=6)


def narma_like(r, h):
    g = torch.Generator().manual_seed(0)
    u = torch.rand(200, 1, generator=g, dtype=torch.float64)
    y = torch.zeros_like(u)
    y[2:] = 0.4 * u[1:-1] * u[:-2] + 0.3 * u[:-2]
    return readout_loss(r, h, (u[:140], y[:140]), (u[140:], y[140:]), washout=10)


@pytest.mark.parametrize("loss", [forecast, narma_like], ids=["forecast", "readout"])
@pytest.mark.parametrize("name", TUNABLE)
def test_hypergradient_matches_central_differences(loss, name):
    r, h = reservoir(), Hyperparameters(2, **START)
    stored = f"log_{name}" if name in LOG_SCALED else name
    loss(r, h).sum().backward()
    analytic = getattr(h, stored).grad.clone()
    step = 1e-4  # smaller steps meet the solve's rounding (1e-6 already costs 1e-3)
    numeric = torch.zeros(2, dtype=torch.float64)
    for e in range(2):
        with torch.no_grad():
            values = []
            for sign in (1, -1):
                getattr(h, stored)[e] += sign * step
                values.append(loss(r, h)[e])
                getattr(h, stored)[e] -= sign * step
        numeric[e] = (values[0] - values[1]) / (2 * step)
    torch.testing.assert_close(analytic, numeric, rtol=1e-5, atol=1e-6 * numeric.abs().max())


def test_tuned_states_equal_the_reservoir_built_with_those_values():
    r, h = reservoir(), Hyperparameters(2, **START)
    u = sine_series(80).expand(2, -1, -1)
    states = harvest(TunedUpdate.of(r, h), u)
    built = Reservoir(
        1,
        20,
        spectral_radius=START["spectral_radius"],
        leak_rate=START["leak_rate"],
        input_scale=START["input_scale"],
        input_bias=START["input_bias"],
        instances=2,
        seed=3,
        dtype=torch.float64,
    )
    expected, _ = built(u)
    torch.testing.assert_close(states, expected, rtol=1e-12, atol=1e-12)


def test_several_sequences_per_instance_and_a_decay_step_as_the_reservoir_does():
    values = dict(spectral_radius=[0.8, 1.1], leak_rate=[0.3, 0.45], input_scale=[0.5, 1.3])
    built = Reservoir(
        2, 20, **values, input_bias=[0.3, -0.4], decay=[2.0, 1.5], instances=2, seed=3,
        dtype=torch.float64,
    )  # fmt: skip
    h = Hyperparameters(2, **values, input_bias=[0.3, -0.4], bounds={"leak_rate": (0.1, 0.5)})
    update = TunedUpdate.of(built, h)
    u = torch.randn(6, 30, 2, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    expected, _ = built(u)  # 3 sequences per instance, instance-major
    x, states = torch.zeros(2, 3, 20, dtype=torch.float64), []
    for t in range(30):
        x = update.step(u[:, t].view(2, 3, 2), x)
        states.append(x.reshape(6, 20))
    torch.testing.assert_close(torch.stack(states, 1), expected, rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="decay 2 times bounds\\['leak_rate'\\] high 1"):
        TunedUpdate.of(built, Hyperparameters(2, leak_rate=0.3))
    with pytest.raises(ValueError, match="one sequence per instance"):
        harvest(update, u)


def test_truncation_leaves_the_loss_and_cuts_the_gradient():
    r = reservoir()
    u = sine_series(60).expand(2, -1, -1)
    h = Hyperparameters(2, **START)
    update = TunedUpdate.of(r, h)
    whole, cut = harvest(update, u), harvest(update, u, truncation=7)
    torch.testing.assert_close(whole, cut)
    (g_whole,) = torch.autograd.grad(whole[:, -1].sum(), h.spectral_radius, retain_graph=True)
    (g_cut,) = torch.autograd.grad(cut[:, -1].sum(), h.spectral_radius)
    assert not torch.allclose(g_whole, g_cut)
    long = harvest(update, u, truncation=60)
    (g_long,) = torch.autograd.grad(long[:, -1].sum(), h.spectral_radius)
    torch.testing.assert_close(g_long, g_whole)


def test_ridge_readout_equals_scikit_learn():
    g = torch.Generator().manual_seed(1)
    z = torch.randn(2, 50, 4, generator=g, dtype=torch.float64)
    y = torch.randn(2, 50, 2, generator=g, dtype=torch.float64)
    ridge = torch.tensor([0.5, 3.0], dtype=torch.float64)
    c = ridge_readout(z, y, ridge)
    for e in range(2):
        model = Ridge(alpha=float(ridge[e])).fit(z[e].numpy(), y[e].numpy())
        np.testing.assert_allclose(c[e, :-1].numpy(), model.coef_.T, rtol=1e-10)
        np.testing.assert_allclose(c[e, -1].numpy(), model.intercept_, rtol=1e-10)


def test_projection_keeps_every_step_in_its_bounds():
    bounds = dict(spectral_radius=(0.5, 1.0), input_scale=(0.1, 1.0), ridge=(1e-6, 1e-2))
    h = Hyperparameters(2, **START, bounds=bounds)  # the start is clamped into the box
    seen = []

    def record(step, losses, hyper):
        seen.append({k: v.detach().clone() for k, v in hyper.values().items()})

    descend(lambda hp: forecast(reservoir(), hp), h, steps=6, lr=1.0, callback=record)
    for values in seen:
        for name, v in values.items():
            low, high = h.bounds[name]
            slack = 1e-12 * max(abs(low), abs(high))  # the exp of a clamped logarithm
            assert bool(((v >= low - slack) & (v <= high + slack)).all()), name


@pytest.mark.parametrize("final_lr", [None, 0.002])
def test_step_sizes_follow_the_cosine_schedule(final_lr):
    """log L linear in the radius: Adam's every step is then its step size (times the box's
    width), so the radius's increments are the schedule itself."""
    frozen = ("leak_rate", "input_scale", "input_bias", "ridge")
    h = Hyperparameters(
        1, spectral_radius=[0.6], bounds=dict(spectral_radius=(0.5, 1.3)), frozen=frozen
    )
    radii = [float(h.spectral_radius.detach()[0])]

    def record(step, losses, hyper):
        radii.append(float(hyper.spectral_radius.detach()[0]))

    steps, lr = 5, 0.02
    descend(
        lambda hp: torch.exp(-hp.spectral_radius),
        h,
        steps=steps,
        lr=lr,
        final_lr=final_lr,
        callback=record,
    )
    end = lr if final_lr is None else final_lr
    expected = [
        end + (lr - end) * (1 + math.cos(math.pi * k / (steps - 1))) / 2 for k in range(steps)
    ]
    np.testing.assert_allclose(np.diff(radii), 0.8 * np.array(expected), rtol=1e-6)


def test_a_negative_final_lr_is_refused():
    with pytest.raises(ValueError, match="final_lr"):
        descend(lambda hp: torch.exp(-hp.spectral_radius), Hyperparameters(1), final_lr=-0.1)


def test_descent_lowers_the_loss_and_instances_are_independent():
    r, h = reservoir(), Hyperparameters(2, **START)
    result = descend(lambda hp: forecast(r, hp), h, steps=8, lr=0.05)
    assert bool((result.best_loss < result.losses[0]).all())
    assert result.losses.shape == (8, 2) and len(result.best) == 2
    # instance 1 alone, on the same reservoir draw, takes the same steps
    alone = Hyperparameters(1, **{k: v[1:] for k, v in START.items()})
    single = descend(lambda hp: forecast(reservoir(1, seed=4), hp), alone, steps=8, lr=0.05)
    torch.testing.assert_close(single.losses[:, 0], result.losses[:, 1], rtol=1e-9, atol=0)


def test_a_setting_on_several_draws_scores_their_mean():
    h = Hyperparameters(2, **START)
    together = forecast(reservoir(6, seed=10), h)  # setting e on draws 10 + 3e … 12 + 3e
    for e in range(2):
        alone = Hyperparameters(1, **{k: v[e : e + 1] for k, v in START.items()})
        each = [forecast(reservoir(1, seed=10 + 3 * e + r), alone) for r in range(3)]
        torch.testing.assert_close(together[e], torch.cat(each).mean(), rtol=1e-10, atol=0)


def test_a_frozen_hyperparameter_does_not_move():
    r = reservoir()
    h = Hyperparameters(2, **START, frozen=("leak_rate", "ridge"))
    descend(lambda hp: forecast(r, hp), h, steps=3, lr=0.1)
    torch.testing.assert_close(h.leak_rate, torch.tensor(START["leak_rate"], dtype=torch.float64))
    torch.testing.assert_close(h.value("ridge"), torch.tensor(START["ridge"], dtype=torch.float64))
    assert "leak_rate" in dict(h.named_buffers())
    assert not any(name == "leak_rate" for name, _ in h.named_parameters())


def test_diverged_instance_returns_to_its_best():
    calls = []

    def loss(hp):
        value = forecast(reservoir(), hp)
        calls.append(len(calls))
        return value if len(calls) == 1 else torch.stack([value[0], value[1] * math.nan])

    h = Hyperparameters(2, **START)
    result = descend(loss, h, steps=3, lr=0.1)
    assert result.best[1] == Hyperparameters(2, **START).settings()[1]  # its first, only finite
    assert result.best[0] != Hyperparameters(2, **START).settings()[0]  # the other moved on
    torch.testing.assert_close(h.spectral_radius[1], torch.tensor(1.1, dtype=torch.float64))


def test_settings_and_state_dict_round_trip():
    h = Hyperparameters(2, **START)
    again = Hyperparameters.from_settings(h.settings())
    for name in TUNABLE:
        torch.testing.assert_close(again.value(name), h.value(name))
    other = Hyperparameters(2)
    other.load_state_dict(h.state_dict())
    assert other.settings() == h.settings()


def test_forecast_loss_from_given_starts_scores_every_step_or_the_last():
    r, h = reservoir(), Hyperparameters(2, **START)
    s, at = sine_series(), torch.tensor([150, 171, 199, 230])

    def loss(**kw):
        return forecast_loss(r, h, s, train=150, washout=20, **{"at": at, **kw})

    # the same starts spread by `starts`, and given by `at`
    spread = forecast_loss(r, h, s, train=150, washout=20, starts=4, horizon=20)
    even = torch.linspace(150, len(s) - 21, 4).long()
    given = forecast_loss(r, h, s, train=150, washout=20, at=even, horizon=20)
    torch.testing.assert_close(spread, given, rtol=0, atol=0)
    # the loops of 6 steps are those of 5 and one more: the last step's error is the rest
    last = loss(horizon=6, score="last")
    every6, every5 = loss(horizon=6), loss(horizon=5)
    torch.testing.assert_close(last, 6 * every6 - 5 * every5, rtol=1e-9, atol=1e-14)
    torch.testing.assert_close(loss(horizon=1, score="last"), loss(horizon=1), rtol=0, atol=0)
    with pytest.raises(ValueError, match=r"at must be .* steps in \[150, 253\]"):
        loss(horizon=6, at=torch.tensor([149]))
    with pytest.raises(ValueError, match="score must be 'every' or 'last'"):
        loss(horizon=6, score="first")


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="bounds may name"):
        Hyperparameters(1, bounds={"radius": (0, 1)})
    with pytest.raises(ValueError, match="bounds\\['ridge'\\] must be positive"):
        Hyperparameters(1, bounds={"ridge": (0.0, 1.0)})
    with pytest.raises(ValueError, match="leak_rate"):
        Hyperparameters(1, bounds={"leak_rate": (0.1, 2.0)})
    with pytest.raises(ValueError, match="frozen"):
        Hyperparameters(1, frozen=("radius",))
    with pytest.raises(ValueError, match="settings need the keys"):
        Hyperparameters.from_settings([{"spectral_radius": 0.9}])
    with pytest.raises(ValueError, match="3 instances are not a multiple of hyper's 2"):
        forecast(reservoir(3), Hyperparameters(2))
    no_bias = Reservoir(1, 10, instances=1, seed=0, dtype=torch.float64)
    with pytest.raises(ValueError, match="no bias input"):
        forecast(no_bias, Hyperparameters(1))
    with pytest.raises(ValueError, match="washout < train"):
        forecast_loss(reservoir(), Hyperparameters(2), sine_series(), train=250, horizon=20)


def test_search_then_refine_refines_the_best_trials():
    pytest.importorskip("optuna")
    r = reservoir(2, seed=[3, 3])  # every trial and every refined setting on one draw
    bounds = dict(spectral_radius=(0.5, 1.2), input_scale=(0.1, 2.0), ridge=(1e-6, 1e-2))

    def objective(params, report):
        h = Hyperparameters.from_settings(params, bounds=bounds)
        with torch.no_grad():
            return forecast(reservoir(len(params), seed=[3] * len(params)), h).log().tolist()

    def suggest(trial):  # the ridge drawn as its exponent: the settings are what this returns
        return {
            "spectral_radius": trial.suggest_float("spectral_radius", 0.5, 1.2),
            "leak_rate": trial.suggest_float("leak_rate", 0.1, 1.0),
            "input_scale": trial.suggest_float("input_scale", 0.1, 2.0, log=True),
            "input_bias": trial.suggest_float("input_bias", -1.0, 1.0),
            "ridge": 10 ** trial.suggest_float("ridge", -6, -2),
        }

    study, result = search_and_refine(
        objective,
        suggest,
        lambda hp: forecast(r, hp),
        trials=6,
        batch=2,
        refine=2,
        steps=4,
        seed=0,
        bounds=bounds,
    )
    best = sorted(study.trials, key=lambda t: t.value)[:2]
    starts = Hyperparameters.from_settings(
        [{**t.params, "ridge": 10 ** t.params["ridge"]} for t in best], bounds=bounds
    )
    with torch.no_grad():  # the descent's first losses are those of the two best trials
        torch.testing.assert_close(result.losses[0], forecast(r, starts), rtol=1e-12, atol=0)
    torch.testing.assert_close(
        result.losses[0].log(), torch.tensor([t.value for t in best]).double()
    )
    assert bool((result.best_loss <= result.losses[0]).all())
