import inspect

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode

from experiments.problems import build, problem
from experiments.recipes import RECIPES
from rl.agents import ESNAgent
from rl.envs import Acrobot
from rl.trainers import FiniteHorizonTrainer
from rl.wrappers import MaskVelocity

TRAINER_DEFAULTS = {
    name: p.default
    for name, p in inspect.signature(FiniteHorizonTrainer.__init__).parameters.items()
    if p.default is not inspect.Parameter.empty and name not in ("seed", "writer", "step_threads")
}


def cartpole_agent(**kwargs):
    settings = dict(hidden_size=40, window=2000, fit_every=500, observe=[0, 2], seed=1)
    return ESNAgent(MaskVelocity(gym.make("CartPole-v1")), **{**settings, **kwargs})


def test_the_agent_reproduces_the_harness_on_acrobot():
    """The same seed gives the same goals, trial for trial, through ESNAgent.learn as
    through experiments.problems.build (the quick schedule)."""
    recipe = RECIPES["acrobot"]["esn-lr"]
    task = problem("acrobot", scale=0.02)
    seed = 11
    run = build("acrobot", recipe, 1, seed=seed, scale=0.02)
    harness, _ = run.train()
    critic = dict(recipe.critic_kwargs)
    trainer = {**TRAINER_DEFAULTS, **recipe.trainer_kwargs}
    named = {k: trainer.pop(k) for k in ("horizon", "gamma", "window", "fit_every", "ridge")}
    agent = ESNAgent(
        task.make(1, seed, recipe.observe, "cpu"),
        hidden_size=critic.pop("hidden_size"),
        episode_start=critic.pop("episode_start"),
        epsilon=task.epsilon_of(recipe.epsilon),
        hold=recipe.hold,
        shaping=dict(task.shaping),
        seed=seed,
        critic_kwargs=critic,
        trainer_kwargs=trainer,
        **named,
    )
    agent.learn(task.steps)
    assert harness.sum() > 0  # goals reached: the comparison is not of two empty records
    assert torch.equal(agent.trainer.recorder.records, harness)
    assert torch.equal(agent.critic.readout.weight, run.trainer.critic.readout.weight)


def test_save_then_load_predicts_the_same_actions_and_states(tmp_path):
    agent = cartpole_agent()
    agent.learn(1000)
    agent.save(tmp_path / "agent.pt")
    loaded = ESNAgent.load(tmp_path / "agent.pt")  # no env: to predict only
    obs = np.random.default_rng(0).normal(size=(6, 4)) * 0.1
    action, state = agent.predict(obs)
    again, state_again = loaded.predict(obs)
    np.testing.assert_array_equal(action, again)
    np.testing.assert_array_equal(state, state_again)
    step, _ = agent.predict(obs, state, episode_start=np.array([True] + [False] * 5))
    step_again, _ = loaded.predict(obs, state_again, episode_start=[True] + [False] * 5)
    np.testing.assert_array_equal(step, step_again)
    with pytest.raises(RuntimeError, match="loaded without an env"):
        loaded.learn(10)
    (tmp_path / "other.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="is not an ESNAgent file"):
        ESNAgent.load(tmp_path / "other.pt")


def test_predict_follows_the_echo_state_the_training_keeps():
    """predict's returned state, fed back, is the trainer's own echo state when the agent
    acts greedily on the training's observations."""
    agent = cartpole_agent(epsilon=0.0)
    agent.learn(600)
    critic, env = agent.critic, agent.env
    state = critic.h.numpy().copy()
    obs = env.observation.numpy()  # already normalised and masked: the critic's input
    q = critic.q_values(env.observation)
    greedy = int(q.argmax(-1))
    # predict takes raw observations: undo the normalisation of the kept entries
    raw = np.zeros((1, 4))
    raw[:, [0, 2]] = obs * agent.scale[[0, 2]] + agent.center[[0, 2]]
    action, new_state = agent.predict(raw, state)
    assert int(action[0]) == greedy
    critic.commit(torch.tensor([greedy]))
    np.testing.assert_allclose(new_state, critic.h.numpy(), rtol=0, atol=1e-12)


def test_resuming_from_a_checkpoint_is_bit_identical(tmp_path):
    def agent():
        return ESNAgent(
            Acrobot(1, observe="angles", seed=3),
            hidden_size=40,
            window=2000,
            fit_every=500,
            horizon=50,
            epsilon=0.1,
            seed=3,
        )

    whole = agent().learn(2000)
    first = agent().learn(1000)
    first.save_checkpoint(tmp_path / "run.pt")
    resumed = agent()
    resumed.load_checkpoint(tmp_path / "run.pt")
    resumed.learn(1000)
    assert resumed.num_timesteps == whole.num_timesteps == 2000
    assert torch.equal(resumed.trainer.recorder.records, whole.trainer.recorder.records)
    assert torch.equal(resumed.critic.readout.weight, whole.critic.readout.weight)
    assert torch.equal(resumed.critic.h, whole.critic.h)


def test_learn_logs_sb3_tags_calls_back_and_stops(tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    calls = []
    agent = cartpole_agent(tensorboard_log=tmp_path)
    agent.learn(3000, callback=lambda a: calls.append(a.num_timesteps) or len(calls) < 3)
    assert calls == [500, 1000, 1500] and agent.num_timesteps == 1500
    agent.trainer.writer.flush()
    (run,) = tmp_path.iterdir()
    assert run.name == "ESNAgent_1"
    tags = EventAccumulator(str(run)).Reload().Tags()["scalars"]
    assert {"rollout/ep_len_mean", "rollout/ep_rew_mean", "time/fps"} <= set(tags)


def test_unsupported_environments_are_refused_naming_what_they_are():
    with pytest.raises(ValueError, match=r"Discrete action space, got Box\(-2.0, 2.0"):
        ESNAgent(gym.make("Pendulum-v1"))
    with pytest.raises(ValueError, match="one-dimensional Box observation space, got Discrete"):
        ESNAgent(gym.make("FrozenLake-v1"))
    vec = gym.make_vec(
        "CartPole-v1",
        2,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": AutoresetMode.DISABLED},
    )
    with pytest.raises(ValueError, match="learns from one environment, got a vector env of 2"):
        ESNAgent(vec)
    with pytest.raises(ValueError, match="learns from one environment, got 4 trials"):
        ESNAgent(Acrobot(4))
    agent = cartpole_agent()
    with pytest.raises(ValueError, match=r"observation must have 4 entries, got shape \(1, 3\)"):
        agent.predict(np.zeros(3))
    with pytest.raises(ValueError, match=r"state must have shape \(2, 40\)"):
        agent.predict(np.zeros((2, 4)), np.zeros((2, 5)))
    with pytest.raises(ValueError, match="total_timesteps"):
        agent.learn(0)
    with pytest.raises(ValueError, match=r"trainer_kwargs must not set \['horizon'\]"):
        ESNAgent(gym.make("CartPole-v1"), trainer_kwargs={"horizon": 5})


def test_the_agent_predicts_on_all_entries_and_reloads_with_its_env(tmp_path):
    """No ``observe``: every entry is fed; action values survive save and load with an env."""
    env = gym.make("CartPole-v1")
    agent = ESNAgent(env, hidden_size=40, action_values=(-1.0, 1.0), fit_every=500, window=1000)
    assert agent._current_epsilon() == 0.3  # the default schedule's start, before learn
    agent.learn(500)
    action, state = agent.predict(np.zeros(4))
    assert action in (0, 1) and state.shape == (1, 40)
    agent.save(tmp_path / "a.pt")
    again = ESNAgent.load(tmp_path / "a.pt", env=gym.make("CartPole-v1"))
    np.testing.assert_array_equal(again.predict(np.zeros(4))[1], state)
    with pytest.raises(ValueError, match=r"observe must index the 4 observation entries"):
        ESNAgent(gym.make("CartPole-v1"), observe=[0, 7])
