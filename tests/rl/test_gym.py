import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

from rl.envs import MountainCar
from rl.envs.gym import ENVIRONMENTS, TIME_LIMITS, FromGymnasium


@pytest.mark.parametrize("env_id", sorted(ENVIRONMENTS))
def test_registered_single_envs_pass_the_gymnasium_checker(env_id):
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # unbounded Box warnings: the state is unbounded
        check_env(env.unwrapped)
    first, _ = env.reset(seed=5)
    again, _ = env.reset(seed=5)
    np.testing.assert_array_equal(first, again)


@pytest.mark.parametrize("env_id", sorted(ENVIRONMENTS))
def test_native_vector_env_steps_and_autoresets_in_the_same_step(env_id):
    vec = gym.make_vec(env_id, num_envs=8, vectorization_mode="vector_entry_point")
    assert vec.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (8, vec.single_observation_space.shape[0])
    obs, reward, terminated, _truncated, _info = vec.step(np.ones(8, dtype=np.int64))
    assert reward.shape == (8,) and terminated.dtype == bool


def test_vector_env_reports_final_observations():
    vec = gym.make_vec(
        "TorchESN/MountainCar-v0",
        num_envs=2,
        vectorization_mode="vector_entry_point",
        observe="full",
    )
    vec.reset(seed=0)
    vec.unwrapped.env.set_state(torch.tensor([[0.49, 1.0], [-0.5, 0.0]], dtype=torch.float64))
    obs, _reward, terminated, _, info = vec.step(np.array([2, 1]))
    assert terminated.tolist() == [True, False]
    assert info["_final_obs"].tolist() == [True, False]
    assert info["final_obs"][0][0] >= 0.5
    assert obs[0, 1] == 0.0 and -1.2 <= obs[0, 0] <= 0.5  # already reset


def test_from_gymnasium_wraps_acrobot_v1_with_velocities_masked():
    vec = gym.make_vec(
        "Acrobot-v1",
        num_envs=3,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": AutoresetMode.DISABLED},
    )
    env = FromGymnasium(vec, observe=[0, 1, 2, 3], seed=0)
    assert env.observation.shape == (3, 4)
    obs, reward, _terminated, _truncated, _ = env.step(torch.tensor([0, 1, 2]))
    assert obs.shape == (3, 4) and reward.tolist() == [-1.0, -1.0, -1.0]
    before = env.observation.clone()
    env.reset(torch.tensor([True, False, False]))
    assert torch.equal(env.observation[1:], before[1:])
    with pytest.raises(ValueError, match=r"AutoresetMode\.DISABLED"):
        FromGymnasium(gym.make_vec("Acrobot-v1", num_envs=2, vectorization_mode="sync"))


def test_gym_env_wraps_the_batched_dynamics():
    env = gym.make("TorchESN/MountainCar-v0", observe="full").unwrapped
    env.reset(seed=1)
    direct = MountainCar(1, seed=1, observe="full")
    for a in [2, 2, 0, 1]:
        obs, *_ = env.step(a)
        ref = direct.step(torch.tensor([a]))[0][0].numpy()
        np.testing.assert_array_equal(obs, ref)


@pytest.mark.parametrize("env_id", sorted(ENVIRONMENTS))
def test_episodes_end_at_the_time_limit(env_id):
    limit = TIME_LIMITS[env_id]
    env = gym.make(env_id)
    assert env.spec.max_episode_steps == limit
    env.reset(seed=0)
    for _ in range(limit - 1):
        _, _, terminated, truncated, _ = env.step(1)  # no push, no torque: no goal
        assert not (terminated or truncated)
    assert env.step(1)[3]
    vec = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point")
    vec.reset(seed=0)
    for _ in range(limit - 1):
        vec.step(np.ones(2, dtype=np.int64))
    assert vec.step(np.ones(2, dtype=np.int64))[3].all()


def test_render_mode_rgb_array_draws_the_state():
    env = gym.make("TorchESN/Acrobot-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (300, 400, 3) and frame.dtype == np.uint8
    env.step(2)
    for _ in range(10):
        env.step(2)
    assert not np.array_equal(frame, env.render())  # the links moved
    for env_id in ("TorchESN/MountainCar-v0", "TorchESN/ModifiedMountainCar-v0"):
        car = gym.make(env_id, render_mode="rgb_array")
        car.reset(seed=0)
        assert car.render().shape == (300, 400, 3)
    plain = gym.make("TorchESN/MountainCar-v0", render_mode=None)
    plain.reset(seed=0)
    assert plain.render() is None
    with pytest.raises(ValueError, match="render_mode must be one of"):
        gym.make("TorchESN/MountainCar-v0", render_mode="human")


def test_vector_reset_honours_a_seed_per_element():
    vec = gym.make_vec(
        "TorchESN/MountainCar-v0", num_envs=4, vectorization_mode="vector_entry_point"
    )
    same, _ = vec.reset(seed=[9, 9, 9, 9])
    assert np.all(same == same[0])  # four copies of the seed-9 start
    different, _ = vec.reset(seed=[9, 10, 11, 12])
    consecutive, _ = vec.reset(seed=9)  # an int seeds element b with 9 + b
    np.testing.assert_array_equal(different, consecutive)
    single = gym.make("TorchESN/MountainCar-v0")
    np.testing.assert_array_equal(single.reset(seed=11)[0], different[2])


def test_non_integer_actions_are_rejected():
    env = gym.make("TorchESN/MountainCar-v0").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be an integer in \[0, 3\), got 1\.7"):
        env.step(1.7)
    with pytest.raises(ValueError, match="action must be an integer"):
        env.step(True)
    env.step(np.int64(2))  # NumPy integers are integers
    vec = gym.make_vec(
        "TorchESN/MountainCar-v0", num_envs=2, vectorization_mode="vector_entry_point"
    )
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="actions must be 2 integers"):
        vec.step(np.array([1.7, 0.2]))


def test_from_gymnasium_over_cartpole_discrete_2_with_native_rewards():
    """CartPole-v1 without velocities: two unordered actions (one-hot in the critic), the
    environment's own +1 rewards, and the trajectory of a plain Gymnasium vector env fed
    the same actions from the same seed."""
    from rl.critics import ESNCritic, default_actions
    from rl.trainers import Exploration, FiniteHorizonTrainer

    def vector():
        return gym.make_vec(
            "CartPole-v1",
            num_envs=2,
            vectorization_mode="sync",
            vector_kwargs={"autoreset_mode": AutoresetMode.DISABLED},
        )

    env = FromGymnasium(vector(), observe=[0, 2], rewards="native", seed=3)
    reference = vector()
    ref_obs, _ = reference.reset(seed=3)
    assert env.num_actions == 2 and default_actions(env) == 2
    for t in range(5):
        action = torch.tensor([t % 2, 1 - t % 2])
        obs, reward, _, _, _ = env.step(action)
        ref_obs, ref_reward, _, _, _ = reference.step(action.numpy())
        assert torch.equal(obs, torch.as_tensor(ref_obs[:, [0, 2]], dtype=torch.float64))
        assert reward.tolist() == ref_reward.tolist() == [1.0, 1.0]
    with pytest.raises(ValueError, match="rewards must be 'goal' or 'native'"):
        FromGymnasium(vector(), rewards="thesis")

    critic = ESNCritic(2, 30, observation_size=2, actions=default_actions(env), density=0.2, seed=0)
    trainer = FiniteHorizonTrainer(
        env,
        critic,
        Exploration(lambda s: 0.1),
        horizon=20,
        window=2000,
        fit_every=500,
        ridge=1e-3,
        seed=0,
    )
    records = trainer.run(1000)  # goal records count failures here: episodes that fell
    assert records.shape == (1, 2) and int(records.sum()) > 0


@pytest.mark.parametrize("mode", ["single", "sync", "vector_entry_point"])
def test_the_time_limit_asked_of_make_is_the_one_honoured(mode):
    """``max_episode_steps`` given to ``gymnasium.make`` or ``make_vec`` (longer or shorter
    than the registered one) is where episodes are truncated, and what the spec says."""
    env_id = "TorchESN/MountainCar-v0"
    for steps in (1500, 40):
        if mode == "single":
            env = gym.make(env_id, max_episode_steps=steps)
            assert env.spec.max_episode_steps == steps
            env.reset(seed=0)
            ends = [env.step(1)[3] for _ in range(steps)]
        else:
            env = gym.make_vec(env_id, num_envs=2, vectorization_mode=mode, max_episode_steps=steps)
            env.reset(seed=0)
            ends = [bool(env.step(np.ones(2, dtype=np.int64))[3].all()) for _ in range(steps)]
        assert not any(ends[:-1]) and ends[-1], (steps, ends.index(True) if any(ends) else None)


class _LastAction(gym.Env):
    """Observes the last action it was given; actions Discrete(3, start=-1)."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float64)
    action_space = gym.spaces.Discrete(3, start=-1)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(1), {}

    def step(self, action):
        assert self.action_space.contains(action), action
        return np.array([float(action)]), -1.0, False, False, {}


def test_from_gymnasium_maps_action_indices_onto_a_discrete_space_with_a_start():
    vector = gym.vector.SyncVectorEnv([_LastAction] * 3, autoreset_mode=AutoresetMode.DISABLED)
    env = FromGymnasium(vector, seed=0)
    assert env.num_actions == 3
    obs, *_ = env.step(torch.tensor([0, 1, 2]))
    assert obs[:, 0].tolist() == [-1.0, 0.0, 1.0]
