"""Property-based tests, second part: trainers' constructors, readout coefficients, windows
of statistics, the time-series generators and the reservoir memory answer any input with a
clear ValueError/TypeError or a finite result of the right shape (as tests/test_properties.py
does for the core's constructors and fits)."""

import math

import numpy as np
import torch
from hypothesis import given
from hypothesis import strategies as st

from rl.critics import ESNCritic
from rl.envs import MountainCar
from rl.schedules import PiecewiseConstant
from rl.trainers import Exploration, FiniteHorizonTrainer, LSTDTrainer, SarsaTrainer
from rl.wrappers import EchoStateMemory
from timeseries.systems import lorenz, mackey_glass, rossler
from torch_esn import Readout, RidgeStatistics, WindowedStatistics

from .test_properties import BAD_SIZES, FAST, outcome, spoil_one, tensor

BAD = {
    "horizon": [0, -3, 2.5, True, math.nan],
    "fit_every": [0, -1, 1.5, None],
    "window": [0, -10, 2.5],
    "gamma": [-0.1, 1.5, math.nan, math.inf],
    "ridge": [-1.0, math.nan, math.inf],
}


@FAST
@given(data=st.data(), spoil=spoil_one(list(BAD)))
def test_the_finite_horizon_trainer_checks_its_settings_when_built(data, spoil):
    settings = dict(
        horizon=data.draw(st.integers(1, 30)),
        fit_every=data.draw(st.sampled_from([50, 100])),
        window=data.draw(st.sampled_from([200, 400])),
        gamma=data.draw(st.floats(0, 1)),
        ridge=data.draw(st.floats(0, 1)),
    )
    if spoil is not None:
        settings[spoil] = data.draw(st.sampled_from(BAD[spoil]))
    env = MountainCar(2, seed=0)
    critic = ESNCritic(2, 20, density=0.3, seed=0)
    exploration = Exploration(PiecewiseConstant((0.3,), ()))
    trainer = outcome(lambda: FiniteHorizonTrainer(env, critic, exploration, **settings))
    if trainer is None:
        assert spoil is not None
        return
    trainer.run(2 * settings["fit_every"])  # two refits on what was accepted
    assert torch.isfinite(critic.readout.weight).all()


@FAST
@given(data=st.data(), kind=st.sampled_from(["sarsa", "lstd"]), spoil=st.booleans())
def test_the_td_trainers_check_their_rates_and_traces_when_built(data, kind, spoil):
    env = MountainCar(2, seed=0)
    critic = ESNCritic(2, 20, density=0.3, seed=0)
    exploration = Exploration(PiecewiseConstant((0.3,), ()))
    if kind == "sarsa":
        value = data.draw(st.floats(1e-4, 0.5))
        bad = data.draw(st.sampled_from([-0.1, math.nan, math.inf]))

        def make():
            return SarsaTrainer(env, critic, exploration, rate=bad if spoil else value)
    else:
        value = data.draw(st.floats(0, 1))
        bad = data.draw(st.sampled_from([-0.1, 1.5, math.nan]))

        def make():
            return LSTDTrainer(env, critic, exploration, trace_decay=bad if spoil else value)

    trainer = outcome(make)
    assert (trainer is None) == spoil
    if trainer is not None:
        trainer.run(20)


@FAST
@given(data=st.data(), spoil=spoil_one(["instances", "rows", "outputs", "rank", "values"]))
def test_set_coefficients_takes_exactly_one_set_per_instance(data, spoil):
    E, F, outputs = (
        data.draw(st.integers(1, 4)),
        data.draw(st.integers(1, 5)),
        data.draw(st.integers(1, 2)),
    )
    readout = Readout(F, outputs, instances=E, dtype=torch.float64)
    shape = [E, F + 1, outputs]
    if spoil == "instances":
        shape[0] = data.draw(st.sampled_from([e for e in (1, E + 1, 2 * E) if e != E]))
    elif spoil == "rows":
        shape[1] = F + data.draw(st.sampled_from([0, 2]))
    elif spoil == "outputs":
        shape[2] = outputs + 1
    c = tensor(tuple(shape), spoil="nan" if spoil == "values" else None)
    if spoil == "rank":
        c = c[0]
    done = outcome(lambda: readout.set_coefficients(c))
    if spoil is not None and (spoil != "instances" or shape[0] != E):
        assert done is None and outcome(lambda: readout.coefficients()) is not None
        return
    assert torch.equal(readout.coefficients(), c)


@FAST
@given(data=st.data(), spoil=spoil_one(["instances", "features", "blocks"]))
def test_a_window_holds_the_sum_of_its_last_blocks(data, spoil):
    E, F, blocks = (
        data.draw(st.integers(1, 3)),
        data.draw(st.integers(1, 4)),
        data.draw(st.integers(1, 4)),
    )
    pushes = data.draw(st.integers(1, 6))
    if spoil == "blocks":
        blocks = data.draw(st.sampled_from(BAD_SIZES))
    window = outcome(lambda: WindowedStatistics(blocks))
    if window is None:
        assert spoil == "blocks"
        return
    made = []
    for k in range(pushes):
        z = tensor((E, 5, F), seed=k)
        y = tensor((E, 5, 1), seed=100 + k)
        made.append(RidgeStatistics.from_data(z, y, instances=E))
        window.push(made[-1])
    if spoil in ("instances", "features"):
        e, f = (E + 1, F) if spoil == "instances" else (E, F + 1)
        odd = RidgeStatistics.from_data(tensor((e, 5, f)), tensor((e, 5, 1)), instances=e)
        assert outcome(lambda: window.push(odd)) is None
    kept = made[-blocks:]
    torch.testing.assert_close(window.total.gram, sum(s.gram for s in kept[1:]) + kept[0].gram)
    torch.testing.assert_close(
        window.total.count, torch.full((E,), 5.0 * len(kept), dtype=torch.float64)
    )


GENERATORS = {
    "lorenz": lambda n, dt, transient, tau: lorenz(n, dt, transient=transient),
    "rossler": lambda n, dt, transient, tau: rossler(n, dt, transient=transient),
    "mackey_glass": lambda n, dt, transient, tau: mackey_glass(n, tau, dt, transient=transient),
}


@FAST
@given(
    data=st.data(),
    name=st.sampled_from(sorted(GENERATORS)),
    spoil=spoil_one(["n_steps", "dt", "transient", "tau"]),
)
def test_generators_give_finite_series_of_the_length_asked_or_refuse(data, name, spoil):
    n, dt = data.draw(st.integers(1, 60)), data.draw(st.sampled_from([0.01, 0.05, 0.1]))
    transient, tau = data.draw(st.integers(0, 50)), data.draw(st.sampled_from([5.0, 17.0]))
    if spoil == "n_steps":
        n = data.draw(st.sampled_from(BAD_SIZES))
    elif spoil == "dt":
        dt = data.draw(st.sampled_from([0.0, -0.01, math.nan, math.inf]))
    elif spoil == "transient":
        transient = data.draw(st.sampled_from([-1, -5, 2.5]))
    elif spoil == "tau":
        tau = data.draw(st.sampled_from([0.0, -3.0, math.nan]))
    series = outcome(lambda: GENERATORS[name](n, dt, transient, tau))
    if series is None:
        assert spoil is not None
        return
    assert series.shape[1] == n and torch.isfinite(series).all()


@FAST
@given(data=st.data(), spoil=spoil_one(["observation_size", "hidden_size", "scale", "obs"]))
def test_the_memory_steps_any_batch_or_refuses(data, spoil):
    M, N, B = (
        data.draw(st.integers(1, 4)),
        data.draw(st.integers(10, 30)),
        data.draw(st.integers(1, 5)),
    )
    scale = np.ones(M)
    if spoil == "observation_size":
        M = data.draw(st.sampled_from(BAD_SIZES))
    elif spoil == "hidden_size":
        N = data.draw(st.sampled_from(BAD_SIZES))
    elif spoil == "scale":
        scale = -np.ones(M)
    memory = outcome(lambda: EchoStateMemory(M, N, scale=torch.as_tensor(scale), density=0.5))
    if memory is None:
        assert spoil in ("observation_size", "hidden_size", "scale")
        return
    obs = tensor((B, M + (1 if spoil == "obs" else 0)), dtype=torch.float32)
    h = memory.start(obs) if spoil != "obs" else None
    if spoil == "obs":
        assert outcome(lambda: memory.start(obs)) is None
        return
    x = memory(obs, h)
    assert x.shape == (B, N) and torch.isfinite(x).all() and x.abs().max() <= memory.state_bound
    np.testing.assert_allclose(memory.arrays().step(obs.numpy(), h.numpy()), x.numpy(), atol=1e-6)
