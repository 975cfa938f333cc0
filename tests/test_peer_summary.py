"""The RecurrentPPO benchmark's summary of seeds run apart, against a hand-computed Welch test
(no RecurrentPPO is trained: the summary reads JSON files back)."""

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def peer():
    spec = importlib.util.spec_from_file_location(
        "recurrent_ppo", ROOT / "benchmarks" / "recurrent_ppo.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def seed_run(seed, ept):
    return {
        "seed": seed,
        "train_steps": 170_000,
        "eval_steps": 20_000,
        "train_seconds": 1.0,
        "goals": round(20 * ept),
        "steps_per_goal": 1000 / ept if ept else float("inf"),
        "goals_per_1000_steps": ept,
        "shortest_episode": None,
    }


def write(path, payload):
    path.write_text(json.dumps(payload))
    return str(path)


def summarise(peer, monkeypatch, *argv):
    monkeypatch.setattr("sys.argv", ["recurrent_ppo.py", "acrobot", *argv])
    peer.main()


def test_summary_tests_esn_trials_against_the_seeds_by_welchs_formula(
    peer, tmp_path, monkeypatch, capsys
):
    ppo, esn = [0.0, 13.6, 7.2], [9.0, 10.5, 11.0, 12.5, 8.0]
    files = [
        write(
            tmp_path / f"ppo_{i}.json",
            {"config": {"problem": "acrobot"}, "results": [seed_run(i, ept)]},
        )
        for i, ept in enumerate(ppo)
    ]
    harness = write(tmp_path / "esn.json", {"results": [{"recipe": "esn-lr", "ept": esn}]})
    summarise(peer, monkeypatch, "--summarise", *files, "--against", harness)
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("protocol:"))

    a, b = np.array(esn), np.array(ppo)
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    t = (a.mean() - b.mean()) / math.sqrt(va + vb)
    dof = (va + vb) ** 2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1))
    half = stats.t.ppf(0.975, dof) * math.sqrt(va + vb)
    diff = a.mean() - b.mean()
    assert f"= {diff:+.2f} [{diff - half:+.2f}, {diff + half:+.2f}]" in line
    assert f"Welch p = {2 * stats.t.sf(abs(t), dof):.2g}," in line
    assert "(5 trials)" in line and "(3 seeds)" in line


def test_summary_refuses_a_seed_twice_another_problems_seeds_and_falls_against_goals(
    peer, tmp_path, monkeypatch, capsys
):
    run = {"config": {"problem": "acrobot"}, "results": [seed_run(4, 6.0)]}
    once = write(tmp_path / "a.json", run)
    again = write(tmp_path / "b.json", run)
    with pytest.raises(SystemExit):
        summarise(peer, monkeypatch, "--summarise", once, again)
    assert "--summarise: seed 4 appears twice" in capsys.readouterr().err
    other = write(tmp_path / "c.json", dict(run, config={"problem": "cartpole"}))
    with pytest.raises(SystemExit):
        summarise(peer, monkeypatch, "--summarise", other)
    assert "holds 'cartpole' seeds, not 'acrobot'" in capsys.readouterr().err
    monkeypatch.setattr("sys.argv", ["recurrent_ppo.py", "cartpole", "--against", once])
    with pytest.raises(SystemExit):
        peer.main()
    assert "cartpole is scored in steps per fall" in capsys.readouterr().err
