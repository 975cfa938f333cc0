"""The experiment harnesses: batched trials equal single runs, shards merge into the
unsplit row, the screens and crossed designs run the harness's trials."""

import dataclasses

import pytest
import torch

from experiments.problems import build
from experiments.recipes import RECIPES
from experiments.rows import Row

MC = RECIPES["mountain-car"]


@pytest.fixture
def one_thread():
    """Batched products equal single ones on one thread (``RidgeStatistics.from_data``)."""
    from torch_esn.threads import threads

    with threads(1):
        yield


@pytest.mark.usefixtures("one_thread")
@pytest.mark.parametrize("problem", ["modified-mountain-car", "acrobot"])
def test_chapter6_batched_trials_equal_single_runs(problem):
    """Trial b of a batch seeded s runs exactly as one trial seeded s + b."""

    recipe = RECIPES[problem]["esn-lr"]
    seed = 1  # MMCP trials 1 and 3 reach the goal in this short run: records to compare
    batched = build(problem, recipe, 3, seed=seed, scale=0.02)
    records, _ = batched.train()
    assert int(records.sum()) > 0 or problem == "acrobot"
    for b in range(3):  # b = 1 too: an odd instance of a batch sits at another alignment
        single = build(problem, recipe, 1, seed=seed + b, scale=0.02)
        alone, _ = single.train()
        assert torch.equal(alone[:, 0], records[:, b])
        w = single.trainer.critic.readout.weight[0]
        assert torch.equal(w, batched.trainer.critic.readout.weight[b])


@pytest.mark.usefixtures("one_thread")
def test_chapter6_shards_merge_into_the_unsplit_row():
    """A row's trials split over worker processes merge into exactly the row run whole."""
    from experiments.rows import merge_shards, run_row, shard_row

    row = Row("modified-mountain-car", "esn-lr", 3, 5, {}, 0.02, True)
    whole = run_row(row)
    parts = shard_row(row, 2)
    assert [(p.trials, p.seed) for p in parts] == [(1, 5), (2, 6)]
    merged = merge_shards([run_row(p) for p in reversed(parts)])
    keys = ("trials", "ept", "records", "mean", "best_tenth", "best", "best_episode")
    for key in (*keys, "goal_episodes", "settled"):
        assert merged[key] == whole[key], key
    assert merged["shards"] == 2
    assert merged["episodes"]["lengths"] == whole["episodes"]["lengths"]
    # each trial's greedy actions over its own episode (after it, a shard pads)
    for b, length in enumerate(whole["episodes"]["lengths"]):
        mine = [step[b] for step in merged["episodes"]["actions"][:length]]
        assert mine == [step[b] for step in whole["episodes"]["actions"][:length]]
    assert merged["episodes"]["best_trials"][0] == whole["episodes"]["best_trials"][0]


@pytest.mark.usefixtures("one_thread")
def test_chapter6_change_sets_the_hold_trainer_and_reservoir_settings_of_every_row(
    monkeypatch, capsys
):
    """``--change`` gives a recipe another hold, trainer or reservoir setting, names the row by it,
    travels with the row's shards, and refuses names or recipes it cannot change."""
    from experiments import chapter6, rows
    from experiments.recipe import changed, parse_change, parse_changes

    assert parse_change("window=40000") == dict(window=40_000)
    assert parse_change("ridge=1e-4") == dict(ridge=1e-4)
    assert parse_change("window=40000, ridge=0") == dict(window=40_000, ridge=0.0)
    assert parse_changes(["window=2,hold=3", "window=4"]) == dict(window=4, hold=3)
    with pytest.raises(ValueError, match="NAME one of"):
        parse_change("radius=0.5")
    with pytest.raises(ValueError, match=r"needs an int value, got '4\.5'"):
        parse_change("hold=4.5")
    with pytest.raises(ValueError, match="hold: needs a positive value, got '0'"):
        parse_change("hold=0")
    with pytest.raises(ValueError, match="ridge: needs a non-negative value"):
        parse_change("ridge=-1e-6")
    assert parse_change("ridge=0") == dict(ridge=0.0)
    assert parse_change("window_shape=exponential") == dict(window_shape="exponential")
    with pytest.raises(
        ValueError, match=r"window_shape: needs one of \['sliding', 'exponential'\]"
    ):
        parse_change("window_shape=box")
    recipe = RECIPES["acrobot"]["esn-lr-sliding40k"]
    before = (recipe.trainer_kwargs["window"], recipe.hold)
    run = build("acrobot", changed(recipe, dict(window=10_000, hold=2)), 1, scale=0.02)
    assert run.trainer.window.blocks == 10 and run.trainer.exploration.hold == 2
    assert (recipe.trainer_kwargs["window"], recipe.hold) == before != (10_000, 2)
    exponential = changed(recipe, dict(window_shape="exponential", window=10_000))
    run = build("acrobot", exponential, 1, scale=0.02)
    assert run.trainer.window.decay == pytest.approx(0.9)  # 1 − fit_every / window
    with pytest.raises(ValueError, match="no setting 'window'"):
        changed(RECIPES["acrobot"]["cmac"], dict(window=1_000))
    # the reservoir's settings go to the critic (a voting agent's members), nowhere else
    assert parse_change("spectral_radius=0.4") == dict(spectral_radius=0.4)
    assert parse_change("distribution=normal") == dict(distribution="normal")
    with pytest.raises(ValueError, match=r"distribution: needs one of \['binary'"):
        parse_change("distribution=cauchy")
    reservoir = dict(spectral_radius=0.25, input_density=1.0)
    radius = changed(recipe, reservoir)
    assert (radius.critic_kwargs["spectral_radius"], radius.trainer_kwargs) == (
        0.25,
        recipe.trainer_kwargs,
    )
    critic = build("acrobot", radius, 1, scale=0.02).trainer.critic
    assert float(critic.reservoir.spectral_radius[0]) == 0.25
    unchanged = build("acrobot", recipe, 1, scale=0.02).trainer.critic
    inputs = int((unchanged.reservoir.weight_ih != 0).sum())  # input density 0.5
    assert int((critic.reservoir.weight_ih != 0).sum()) > inputs
    voters = changed(RECIPES["modified-mountain-car"]["esn-lr-vote10-n100"], reservoir)
    members = build("modified-mountain-car", voters, 1, scale=0.02).trainer.critic.members
    assert members.reservoir.spectral_radius.tolist() == [0.25] * 10
    with pytest.raises(ValueError, match="'tiles' critic has no reservoir setting 'density'"):
        changed(RECIPES["acrobot"]["cmac"], dict(density=0.1))
    mixed = RECIPES["acrobot"]["esn-lr-vote10-n100-mixed-radii-sliding20k"]  # radii per member
    with pytest.raises(ValueError, match="'spectral_radius' is set per member"):
        changed(mixed, dict(spectral_radius=0.3))
    assert changed(mixed, dict(input_scale=0.1)).critic_kwargs["input_scale"] == 0.1

    built = []
    monkeypatch.setattr(
        rows, "build", lambda p, r, *a, **k: built.append(r) or build(p, r, *a, **k)
    )
    row = Row("modified-mountain-car", "esn-lr", 2, 5, {}, 0.02, False, (("window", 2000),))
    whole = rows.run_row(row)
    assert whole["recipe"] == "esn-lr+window=2000" and built[-1].trainer_kwargs["window"] == 2000
    parts = rows.shard_row(row, 2)
    assert [p.changes for p in parts] == [row.changes] * 2
    assert rows.merge_shards([rows.run_row(p) for p in parts])["ept"] == whole["ept"]
    assert rows.run_row(dataclasses.replace(row, changes=()))["recipe"] == "esn-lr"
    assert built[-1] is RECIPES["modified-mountain-car"]["esn-lr"]

    argv = ["chapter6", "acrobot", "--recipe", "cmac", "--change", "window=1000"]
    monkeypatch.setattr("sys.argv", argv)
    with pytest.raises(SystemExit):
        chapter6.main()
    assert "--recipe cmac: its 'sarsa' trainer has no setting 'window'" in capsys.readouterr().err


def test_the_best_trials_greedy_episodes_are_reported_with_their_runs(capsys):
    from experiments.chapter6 import print_greedy_episodes

    # trial 0 "+ + − −" (2 runs), trial 1 "+ − +" (3 runs, the 4th step not in it), trial 2
    # "− − − −" (1 run); an episode as long as the cap timed out (greedy_episodes' lengths)
    actions = [[2, 2, 0], [2, 0, 0], [0, 2, 0], [0, 0, 0]]
    r = dict(recipe="esn-lr", episodes=dict(actions=actions, lengths=[4, 3, 4], best_trials=[1, 0]))
    print_greedy_episodes(r, dict(steps=63, runs=10), cap=4)
    assert capsys.readouterr().out == (
        "esn-lr: greedy episodes of the best trials: trial 1 3 steps in 3 runs, "
        "trial 0 4 steps in 2 runs; of the 1 at the goal, the fewest runs, 3, in 1 (3–3 steps); "
        "the yardstick's path 63 steps in 10 runs\n"
    )
    print_greedy_episodes(r, dict(steps=78.0), cap=5)  # value iteration: no path to count
    assert capsys.readouterr().out.endswith(
        "of the 3 at the goal, the fewest runs, 1, in 1 (4–4 steps)\n"
    )
    print_greedy_episodes(r, dict(steps=78.0), cap=3)  # none at the goal
    assert capsys.readouterr().out.endswith("trial 0 4 steps in 2 runs\n")


def test_more_shards_than_workers_report_the_row_wall_time_and_a_resident_bound():
    """Shards run two at a time: the row's time is its wall time, not the slowest shard's,
    and its memory the two largest peaks, not all four."""
    from experiments.rows import merge_shards

    parts = [
        dict(
            seed=s,
            ept=[float(s)],
            records=[[s]],
            seconds=10.0 + s,
            peak_rss_gb=g,
            best_episode=None,
            episodes=None,
            goal_episodes=[[100 + s] * s],
        )
        for s, g in zip((0, 1, 2, 3), (1.0, 4.0, 2.0, 3.0), strict=True)
    ]
    merged = merge_shards(parts[::-1], workers=2, wall=30.0)
    assert merged["ept"] == [0.0, 1.0, 2.0, 3.0]
    assert merged["goal_episodes"] == [[], [101], [102, 102], [103, 103, 103]]
    expected = 4000 / (1000 / 101 + 1000 / 102 + 1000 / 103)  # four trials, one without a goal
    assert merged["settled"]["median"] == pytest.approx(expected, rel=1e-12)
    assert merged["seconds"] == 30.0
    assert merged["peak_rss_gb"] == 7.0
    side_by_side = merge_shards(parts, workers=4, wall=99.0)
    assert side_by_side["seconds"] == 13.0
    assert side_by_side["peak_rss_gb"] == 10.0


def test_cartpole_scaled_observations_are_the_raw_ones_over_the_limits():
    pytest.importorskip("gymnasium")
    from experiments import cartpole

    raw = cartpole.build_trainer(2, 5, hidden_size=50, horizon=10, scaled=False).trainer
    scaled = cartpole.build_trainer(2, 5, hidden_size=50, horizon=10, scaled=True).trainer
    limits = torch.tensor([2.4, 0.2095], dtype=torch.float64)
    torch.testing.assert_close(scaled.env.observation, raw.env.observation / limits)
    action = torch.tensor([0, 1])
    for _ in range(3):
        obs, *_ = scaled.env.step(action)
        raw_obs, *_ = raw.env.step(action)
        torch.testing.assert_close(obs, raw_obs / limits)


@pytest.mark.usefixtures("one_thread")
def test_reservoir_screen_trials_equal_single_runs_of_their_setting():
    """Trial s·K + k of a screen is setting s on reservoir draw k (seed + k), with the
    streams of a trial seeded seed + s·K + k: one run of that setting alone."""
    from experiments.recipe import parse_variant
    from experiments.reservoir_screen import build_screen

    change = parse_variant("spectral_radius=0.6,input_scale=0.3")
    assert change == dict(spectral_radius=0.6, input_scale=0.3)
    batch, settings = build_screen("modified-mountain-car", "esn-lr", [change], 2, 7, scale=0.05)
    assert settings[0] == dict(spectral_radius=0.4, input_scale=0.07, leak_rate=0.05 / 0.125)
    assert settings[1] == dict(spectral_radius=0.6, input_scale=0.3, leak_rate=0.05 / 0.125)
    records, _ = batch.train()
    recipe = RECIPES["modified-mountain-car"]["esn-lr"]
    for s, k in [(0, 1), (1, 0)]:
        alone = recipe.but(critic_kwargs=dict(settings[s], time_constant=None, dt=None))
        run = build(
            "modified-mountain-car", alone, 1, seed=7 + 2 * s + k, scale=0.05, reservoir_seed=7 + k
        )
        mine, _ = run.train()
        assert torch.equal(mine[:, 0], records[:, 2 * s + k])
        w = run.trainer.critic.readout.weight[0]
        assert torch.equal(w, batch.trainer.critic.readout.weight[2 * s + k])
    reservoir = batch.trainer.critic.reservoir
    plain = build("modified-mountain-car", recipe, 1, seed=7 + 1).trainer.critic.reservoir
    for b in (1, 3):  # draw 1 under both settings: the seed-8 basis
        assert torch.equal(
            reservoir.recurrent_basis.to_dense()[b], plain.recurrent_basis.to_dense()[0]
        )
    with pytest.raises(ValueError, match="NAME one of"):
        parse_variant("radius=0.5")


def test_reservoir_screen_of_voting_agents_sets_every_member():
    from experiments.reservoir_screen import build_screen

    batch, settings = build_screen(
        "acrobot", "esn-lr-vote10-n100-sliding40k-hold2", [dict(leak_rate=0.9)], 2, 3, scale=0.02
    )
    members = batch.trainer.critic.members.reservoir
    assert members.leak_rate.tolist() == [settings[0]["leak_rate"]] * 20 + [0.9] * 20
    agent = build("acrobot", RECIPES["acrobot"]["esn-lr-vote10-n100-sliding40k-hold2"], 1, seed=4)
    basis = members.recurrent_basis.to_dense()
    theirs = agent.trainer.critic.members.reservoir.recurrent_basis.to_dense()
    assert torch.equal(basis[10:20], theirs) and torch.equal(basis[30:40], theirs)
    with pytest.raises(ValueError, match="gives its members settings of their own"):
        build_screen(
            "acrobot", "esn-lr-vote10-n100-mixed-radii-sliding20k", [dict(leak_rate=0.9)], 2, 3
        )


def test_mountain_car_variant_rows_rescale_the_recipes_own_reservoir_draws():
    """A ``--variant`` row of the chapter-5 harness runs trial b on the reservoir draw of the
    recipe's trial b (the same unit-radius basis and input basis), with its coefficients."""
    from experiments.mountain_car import row_recipe

    setting = (("spectral_radius", 0.6), ("leak_rate", 0.5))
    own = build("mountain-car", MC["esn-lstd-mor-delay"], 2, seed=5).trainer.critic.reservoir
    recipe = row_recipe("esn-lstd-mor-delay", setting)
    changed = build("mountain-car", recipe, 2, seed=5).trainer.critic.reservoir
    assert own.spectral_radius.tolist() == [0.9, 0.9] and own.leak_rate.tolist() == [1.0, 1.0]
    assert changed.spectral_radius.tolist() == [0.6, 0.6]
    assert changed.leak_rate.tolist() == [0.5, 0.5]
    assert changed.input_scale.tolist() == own.input_scale.tolist()
    assert torch.equal(changed.recurrent_basis.to_dense(), own.recurrent_basis.to_dense())
    assert torch.equal(changed.input_basis.to_dense(), own.input_basis.to_dense())
    eigenvalues = torch.linalg.eigvals(changed.weight_hh.to_dense()[1])
    assert float(eigenvalues.abs().max()) == pytest.approx(0.6, rel=1e-9)


def test_mountain_car_variant_rows_are_paired_with_their_recipes_trial_by_trial():
    from experiments.mountain_car import paired_settings

    row = dict(critic="esn-lr", trials=3, repeats=1, schedule_steps=31_000)
    results = [
        dict(row, setting={}, final_five_ept=[30.0, 31.0, 32.0]),
        dict(row, setting={"spectral_radius": 0.6}, final_five_ept=[31.0, 33.0, 32.0]),
        dict(row, repeats=2, setting={"leak_rate": 0.5}, final_five_ept=[1.0, 2.0, 3.0]),
    ]
    paired_settings(results)
    c = results[1]["versus_recipe"]
    assert c["difference"] == pytest.approx(1.0)  # the differences 1, 2, 0
    assert c["standard_error"] == pytest.approx(1.0 / 3**0.5)
    assert "versus_recipe" not in results[2]  # no recipe row on its schedule to pair with


def test_mountain_car_variant_names_a_critic_without_a_reservoir(monkeypatch, capsys):
    from experiments import mountain_car

    monkeypatch.setattr(
        "sys.argv",
        ["mountain_car", "--critic", "table", "esn-lr", "--variant", "spectral_radius=0.5"],
    )
    with pytest.raises(SystemExit):
        mountain_car.main()
    assert "--variant changes a reservoir; --critic table has none" in capsys.readouterr().err
    argv = ["mountain_car", "--critic", "esn-lr", "--variant", "radius=0.5"]
    monkeypatch.setattr("sys.argv", argv)
    with pytest.raises(SystemExit):
        mountain_car.main()
    assert "NAME one of ['input_scale', 'leak_rate', 'spectral_radius']" in capsys.readouterr().err


@pytest.mark.usefixtures("one_thread")
def test_the_crossed_design_runs_the_harness_trials_and_analyses_every_pair():
    """The pair (s, s) is the harness's trial seeded s (its reservoir and its streams); a
    reservoir draw under another stream keeps its reservoir; the analysis sees every pair."""
    from experiments import crossed
    from experiments.rows import run_row

    blocks = [
        crossed.run_block("modified-mountain-car", "esn-lr", [r], [1, 3], scale=0.02)
        for r in (1, 3)
    ]
    assert blocks[0]["pairs"] == [(1, 1), (1, 3)]
    whole = run_row(Row("modified-mountain-car", "esn-lr", 3, 1, {}, 0.02))
    ept = {tuple(p): v for b in blocks for p, v in zip(b["pairs"], b["ept"], strict=True)}
    assert ept[(1, 1)] == whole["ept"][0] and ept[(3, 3)] == whole["ept"][2]
    assert whole["goal_episodes"][0] == blocks[0]["goal_episodes"][0]
    built = build(
        "modified-mountain-car",
        RECIPES["modified-mountain-car"]["esn-lr"],
        2,
        seed=1,
        reservoir_seed=[3, 3],
        stream_seed=[1, 3],
        scale=0.02,
    )
    one = build("modified-mountain-car", RECIPES["modified-mountain-car"]["esn-lr"], 1, seed=3)
    w = built.trainer.critic.reservoir.weight_hh
    assert torch.equal(w[0], w[1]) and torch.equal(w[0], one.trainer.critic.reservoir.weight_hh[0])

    # the analysis, on hand-made blocks: a reservoir row ahead under every stream
    made = [
        dict(pairs=[(r, e) for e in (0, 1, 2)], ept=ept, goal_episodes=[[100], [90, 80, 95], []])
        for r, ept in ((0, [9.0, 7.0, 8.5]), (1, [4.0, 3.0, 5.0]), (2, [6.0, 6.5, 4.0]))
    ]
    result = crossed.analyse(made[::-1])
    assert result["ept"]["table"][0] == [9.0, 7.0, 8.5]  # rows in seed order
    assert result["settled"]["table"][0] == [10.0, 1000 / 90, 0.0]  # the lower median
    assert result["ept"]["analysis"]["rows"]["p"] < 0.05
    # every row's settled policies alike: additive, so no analysis, and the reason kept
    assert result["settled"]["analysis"] is None and "additive" in result["settled"]["reason"]
    with pytest.raises(ValueError, match=r"every \(reservoir, stream\) pair exactly once"):
        crossed.analyse(made[:1] + made[:1])
