"""The example scripts run and score as their peers' own tools say."""

import pytest

from .examples import load_example


def run_example(name, argv, monkeypatch, capsys):
    monkeypatch.setattr("sys.argv", [name, *argv])
    load_example(name).main()
    return capsys.readouterr().out


def test_the_intrinsic_plasticity_example_brings_the_units_spread_to_its_target(
    monkeypatch, capsys
):
    out = run_example("intrinsic_plasticity", ["--reservoirs", "2"], monkeypatch, capsys)
    rows = [line.split() for line in out.splitlines() if line.split()[:1] in (["0"], ["1"])]
    assert len(rows) == 2
    for _, before, after, nrmse_before, nrmse_after in rows:
        assert abs(float(after) - 0.2) < abs(float(before) - 0.2)  # towards σ = 0.2
        assert float(nrmse_after) < float(nrmse_before)  # the over-driven reservoir mended


def test_the_sklearn_pipeline_example_beats_a_memoryless_ridge(monkeypatch, capsys):
    out = run_example("sklearn_pipeline", [], monkeypatch, capsys)
    held_out = [float(line.rsplit(" ", 1)[1]) for line in out.splitlines() if "held-out" in line]
    esn, memoryless = held_out
    assert esn > memoryless + 0.2


@pytest.mark.parametrize("observe", ["memory", "lstm"])
def test_the_pendulum_example_scores_as_stable_baselines3_evaluates(observe, monkeypatch):
    """The example's deterministic evaluation (the LSTM's state carried, reset at episode
    starts) against sb3's own ``evaluate_policy`` on the same fresh environments."""
    pytest.importorskip("sb3_contrib" if observe == "lstm" else "stable_baselines3")
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import VecNormalize

    example = load_example("ppo_pendulum_memory")
    monkeypatch.setattr(example, "PPO", dict(example.PPO, n_steps=64, n_epochs=2))
    model, train_env, _ = example.train(0, 256, observe)
    ours = example.evaluate(model, train_env, 0, observe, episodes=2)
    env = make_vec_env(
        "Pendulum-v1", n_envs=1, seed=10_000, wrapper_class=example.make_env(observe, 0)
    )
    env = VecNormalize(env, norm_obs=True, norm_reward=False, training=False)
    env.obs_rms = train_env.obs_rms
    reference, _ = evaluate_policy(model, env, n_eval_episodes=2, deterministic=True)
    assert ours == pytest.approx(reference, rel=1e-6)  # sb3 sums the rewards in float32
    assert -16.3 * 200 <= ours <= 0  # Pendulum's reward bounds over 200 steps


def test_the_sac_pendulum_example_scores_as_stable_baselines3_evaluates(monkeypatch):
    """SAC with the echo state in its replay buffer: the example's evaluation against sb3's
    ``evaluate_policy`` on the same fresh environment."""
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy

    example = load_example("sac_pendulum_memory")
    monkeypatch.setattr(example, "SAC", dict(example.SAC, learning_starts=64, batch_size=32))
    model, train_env, _ = example.train(0, 128, "memory")
    assert model.observation_space.shape == (3 + example.MEMORY["hidden_size"],)
    ours = example.evaluate(model, train_env, 0, "memory", episodes=2)
    env = make_vec_env(
        "Pendulum-v1", n_envs=1, seed=10_000, wrapper_class=example.make_env("memory", 0)
    )
    reference, _ = evaluate_policy(model, env, n_eval_episodes=2, deterministic=True)
    assert ours == pytest.approx(reference, rel=1e-6)
    assert -16.3 * 200 <= ours <= 0  # Pendulum's reward bounds over 200 steps
