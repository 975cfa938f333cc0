import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

from rl.envs import MountainCar
from rl.envs.gym import ENVIRONMENTS, FromGymnasium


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
