"""The example scripts and the experiment harnesses build the same learners."""

import pytest
import torch

from experiments.problems import build
from experiments.recipes import RECIPES

from .examples import load_example

MC = RECIPES["mountain-car"]


def settings(trainer):
    """What a trainer and its critic were built with, as comparable values."""
    critic, env = trainer.critic, trainer.env
    out = dict(
        trainer=type(trainer).__name__,
        critic=type(critic).__name__,
        observe=env.observe,
        hold=trainer.exploration.hold,
        epsilon=[trainer.exploration.epsilon(s) for s in range(0, 31_000, 500)],
    )
    for name in ("horizon", "fit_every", "ridge", "standardize", "fit_random", "rate", "gamma"):
        if hasattr(trainer, name):
            out[name] = getattr(trainer, name)
    out["select_readouts"] = getattr(trainer, "selection", None) is not None
    if hasattr(trainer, "window"):  # a sliding window's blocks, or an exponential one's λ
        out["window"] = getattr(trainer.window, "blocks", None) or trainer.window.decay
    if hasattr(critic, "reservoir"):
        res = critic.reservoir
        out.update(
            hidden_size=res.hidden_size,
            density=res.density,
            episode_start=critic.episode_start,
            rest_grid=critic.rest_grid,
            coefficients=[res.spectral_radius.tolist(), res.input_scale.tolist()],
        )
    return out


@pytest.mark.parametrize("example, recipe", [("esn_lr", "esn-lr"), ("lookup_table", "table")])
def test_the_mountain_car_example_builds_the_harness_recipe(example, recipe):
    make = getattr(load_example("mountain_car"), example)
    trainer, schedule = make(4, 1, 0, "cpu")
    run = build("mountain-car", MC[recipe], 4, repeats=1, seed=0)
    assert settings(trainer) == settings(run.trainer)
    assert schedule.total_steps == run.problem.steps == 31_000


def test_the_mountain_car_voting_recipe_splits_into_agents_exactly():
    """Agent b of a run seeded s is the one agent of a run seeded s + b (so 150 agents run
    as chunks), and its members are ESN_lr's critics (same settings, seeds (s + b)·P + p)."""
    batched = build("mountain-car", MC["esn-lr-vote10"], 2, seed=3)
    members = batched.trainer.critic.members
    assert batched.trainer.critic.population == 10 and members.readout.instances == 20
    single_lr = build("mountain-car", MC["esn-lr"], 1, seed=(3 + 1) * 10 + 7).trainer.critic
    assert torch.equal(
        members.reservoir.weight_hh.to_dense()[17], single_lr.reservoir.weight_hh.to_dense()[0]
    )
    records = batched.trainer.run(3000)
    alone = build("mountain-car", MC["esn-lr-vote10"], 1, seed=4)
    assert torch.equal(alone.trainer.run(3000)[:, 0], records[:, 1])
    assert int(records.sum()) > 0


@pytest.mark.parametrize(
    "problem, example, extra",
    [
        ("modified-mountain-car", "modified_mountain_car", ()),
        ("acrobot", "acrobot", ("rk4",)),
    ],
)
def test_the_chapter6_examples_build_the_harness_recipe(problem, example, extra):

    make = load_example(example).esn_lr
    trainer, shaping, steps, scored = make(3, 0.2, 0, "cpu", *extra)
    run = build(problem, RECIPES[problem]["esn-lr"], 3, seed=0, scale=0.2)
    ours, theirs = settings(trainer), settings(run.trainer)
    assert ours == theirs
    res, other = trainer.critic.reservoir, run.trainer.critic.reservoir
    assert torch.equal(res.leak_rate, other.leak_rate) and torch.equal(res.decay, other.decay)
    assert torch.equal(res.weight_hh.to_dense(), other.weight_hh.to_dense())
    stores = (getattr(t.window, "store", None) for t in (trainer, run.trainer))
    assert type(next(stores)) is type(next(stores))
    assert (steps, scored) == (run.problem.steps, run.problem.scored)
    every = range(0, steps, 250)
    assert [trainer.exploration.epsilon(s) for s in every] == [
        run.problem.epsilon(s) for s in every
    ]
    assert {k: [v(s) for s in every] for k, v in shaping.items()} == {
        k: [v(s) for s in every] for k, v in run.problem.shaping.items()
    }
    assert type(trainer.env) is type(run.trainer.env)
    for name in ("integrator", "angle_convention", "start", "max_steps"):
        assert getattr(trainer.env, name, None) == getattr(run.trainer.env, name, None)


@pytest.mark.parametrize(
    "problem, example, extra",
    [
        ("modified-mountain-car", "modified_mountain_car", ()),
        ("acrobot", "acrobot", ("rk4",)),
    ],
)
def test_the_chapter6_examples_vote_with_the_harness_recipes_members(problem, example, extra):

    trainer, *_ = load_example(example).esn_lr(2, 0.2, 3, "cpu", *extra, None, 1, 10)
    run = build(problem, RECIPES[problem]["esn-lr-vote10"], 2, seed=3, scale=0.2)
    ours, theirs = trainer.critic, run.trainer.critic
    assert (ours.population, ours.rule) == (theirs.population, theirs.rule) == (10, "majority")
    assert settings(trainer) == settings(run.trainer)
    assert torch.equal(
        ours.members.reservoir.weight_hh.to_dense(), theirs.members.reservoir.weight_hh.to_dense()
    )


@pytest.mark.parametrize(
    "problem, example, extra",
    [
        ("modified-mountain-car", "modified_mountain_car", ()),
        ("acrobot", "acrobot", ("rk4",)),
    ],
)
def test_the_chapter6_examples_select_readouts_as_the_harness_recipe(problem, example, extra):

    trainer, *_ = load_example(example).esn_lr(2, 0.2, 3, "cpu", *extra, None, 1, 1, True)
    run = build(problem, RECIPES[problem]["esn-lr-select"], 2, seed=3, scale=0.2)
    assert settings(trainer) == settings(run.trainer)
    assert settings(trainer)["select_readouts"]
