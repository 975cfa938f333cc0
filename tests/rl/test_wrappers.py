import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

from rl.wrappers import (
    EchoStateObservation,
    MaskVelocity,
    VectorEchoStateObservation,
    input_normalisation,
)

from .memory_reference import reference_reservoir


def hand_loop(reservoir, center, scale, steps, num_actions=None):
    """Echo states by Reservoir.step, one element and one step at a time: ``steps`` is a
    list of (obs, action or None, starts) per element, starts meaning the obs is an
    episode's first."""
    states = []
    h = None
    for obs, action, starts in steps:
        u = (np.asarray(obs, np.float64) - center) / scale
        if num_actions is not None:
            a = np.zeros(num_actions) if starts or action is None else np.eye(num_actions)[action]
            u = np.concatenate([u, a])
        u = torch.as_tensor(u).unsqueeze(0)
        if starts:
            h = torch.zeros(1, reservoir.hidden_size, dtype=torch.float64)
        h = reservoir.step(u, h)
        states.append(h[0].numpy().copy())
    return states


def cartpole_steps(env, actions, seed):
    """(obs, previous action, starts) of a plain CartPole run with resets, and the actions."""
    obs, _ = env.reset(seed=seed)
    out = [(obs, None, True)]
    for a in actions:
        obs, _, terminated, truncated, _ = env.step(a)
        out.append((obs, a, False))
        if terminated or truncated:
            obs, _ = env.reset()
            out.append((obs, None, True))
    return out


def test_the_single_wrapper_matches_a_hand_written_loop_over_reservoir_step():
    actions = np.random.default_rng(1).integers(2, size=300).tolist()
    wrapped = EchoStateObservation(
        gym.make("CartPole-v1"), 30, previous_action="one-hot", dtype=torch.float64
    )
    got = []
    obs, _ = wrapped.reset(seed=3)
    got.append(obs)
    for a in actions:
        obs, _, terminated, truncated, _ = wrapped.step(a)
        got.append(obs)
        if terminated or truncated:
            obs, _ = wrapped.reset()
            got.append(obs)
    center, scale = input_normalisation(gym.make("CartPole-v1").observation_space)
    steps = cartpole_steps(gym.make("CartPole-v1"), actions, seed=3)
    expected = hand_loop(reference_reservoir(wrapped.memory), center, scale, steps, 2)
    assert len(got) == len(expected) > len(actions)  # episodes ended and restarted
    for row, (obs, _, _), state in zip(got, steps, expected, strict=True):
        np.testing.assert_array_equal(row[:4], obs)
        np.testing.assert_allclose(row[4:], state, rtol=0, atol=1e-12)


@pytest.mark.parametrize("mode", ["NEXT_STEP", "SAME_STEP", "DISABLED"])
def test_the_vector_wrapper_restarts_each_element_under_every_autoreset_mode(mode):
    """Each element's echo states equal the hand loop over that element's own episodes."""
    B, T = 3, 120
    vec = gym.make_vec(
        "CartPole-v1",
        B,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": AutoresetMode[mode]},
    )
    wrapped = VectorEchoStateObservation(vec, 20, previous_action="one-hot", dtype=torch.float64)
    rng = np.random.default_rng(0)
    obs, _ = wrapped.reset(seed=7)
    lanes = [[(obs[b, :4], None, True, obs[b, 4:])] for b in range(B)]
    restarting = np.zeros(B, bool)
    finals = 0
    for _ in range(T):
        actions = rng.integers(2, size=B)
        obs, _, terminated, truncated, info = wrapped.step(actions)
        ended = terminated | truncated
        for b in range(B):
            if mode == "NEXT_STEP" and restarting[b]:
                lanes[b].append((obs[b, :4], None, True, obs[b, 4:]))
            elif mode == "SAME_STEP" and ended[b]:
                final = info["final_obs"][b]
                lanes[b].append((final[:4], int(actions[b]), False, final[4:]))
                lanes[b].append((obs[b, :4], None, True, obs[b, 4:]))
                finals += 1
            else:
                lanes[b].append((obs[b, :4], int(actions[b]), False, obs[b, 4:]))
        if mode == "DISABLED" and ended.any():
            obs, _ = wrapped.reset(options={"reset_mask": ended})
            for b in np.flatnonzero(ended):
                lanes[b].append((obs[b, :4], None, True, obs[b, 4:]))
        restarting = ended
    assert sum(s[2] for lane in lanes for s in lane) > B  # episodes restarted
    if mode == "SAME_STEP":
        assert finals > 0
    reference = reference_reservoir(wrapped.memory)
    center, scale = input_normalisation(vec.single_observation_space)
    for lane in lanes:
        expected = hand_loop(reference, center, scale, [s[:3] for s in lane], 2)
        np.testing.assert_allclose(
            np.stack([s[3] for s in lane]), np.stack(expected), rtol=0, atol=1e-12
        )


def test_wrapped_envs_pass_the_gymnasium_checker_and_copies_share_one_reservoir():
    for env in (
        EchoStateObservation(MaskVelocity(gym.make("CartPole-v1")), 16),
        EchoStateObservation(gym.make("Pendulum-v1"), 16, previous_action="value"),
        EchoStateObservation(gym.make("CartPole-v1"), 16, episode_start="rest"),
    ):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # unbounded Box entries (CartPole's velocities)
            check_env(env, skip_render_check=True)
    first = EchoStateObservation(gym.make("CartPole-v1"), 16, seed=4)
    second = EchoStateObservation(gym.make("CartPole-v1"), 16, seed=4)
    a, _ = first.reset(seed=0)
    b, _ = second.reset(seed=0)
    np.testing.assert_array_equal(a, b)
    other = EchoStateObservation(gym.make("CartPole-v1"), 16, seed=5)
    c, _ = other.reset(seed=0)
    assert not np.array_equal(a[4:], c[4:])


def test_a_rest_start_is_a_fixed_point_of_the_wrapper_update():
    env = EchoStateObservation(
        gym.make("CartPole-v1"), 25, episode_start="rest", dtype=torch.float64
    )
    obs, _ = env.reset(seed=0)
    update = env.update
    again = update.step(obs[None, :4], obs[None, 4:])
    np.testing.assert_allclose(again[0], obs[4:], rtol=0, atol=1e-5)  # the solve's tolerance


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_the_wrappers_rest_start_is_the_reservoirs_rest_state(dtype):
    env = EchoStateObservation(
        gym.make("Pendulum-v1"), 30, episode_start="rest", previous_action="value", dtype=dtype
    )
    obs = np.random.default_rng(0).uniform(-1, 1, (5, 3)).astype(env.update.dtype)
    u = torch.from_numpy(env.update.inputs(obs, None))
    expected = env.memory.reservoir.rest_state(u).numpy()  # torch_esn.rest, in torch
    tolerance = 1e-6 if dtype == torch.float32 else 1e-12
    np.testing.assert_allclose(env.update.start(obs), expected, rtol=0, atol=tolerance)


def test_continuous_actions_are_scaled_by_their_bounds():
    env = EchoStateObservation(gym.make("Pendulum-v1"), 16, previous_action="value")
    assert env.encoding(np.array([2.0]), 1, np.float32).tolist() == [[1.0]]
    assert env.encoding(np.array([-1.0]), 1, np.float32).tolist() == [[-0.5]]


def test_the_echo_state_saves_and_restores_with_the_env():
    env = EchoStateObservation(gym.make("CartPole-v1"), 10)
    env.reset(seed=0)
    env.step(1)
    saved = env.state_dict()
    env.step(0)
    env.load_state_dict(saved)
    np.testing.assert_array_equal(env.state_dict()["echo_state"], saved["echo_state"])
    again, *_ = env.step(0)  # the next state follows from the restored one
    np.testing.assert_array_equal(
        env.update.step(again[None, :4], saved["echo_state"].numpy()), again[None, 4:]
    )
    with pytest.raises(ValueError, match=r"echo_state must be a tensor of shape \(1, 10\)"):
        env.load_state_dict({"echo_state": torch.zeros(2, 10)})


def test_unsupported_spaces_are_refused_naming_them():
    with pytest.raises(ValueError, match=r"one-dimensional Box.*Discrete"):
        EchoStateObservation(gym.make("FrozenLake-v1"))
    with pytest.raises(ValueError, match=r"one-hot.*needs a Discrete action space.*Box"):
        EchoStateObservation(gym.make("Pendulum-v1"), previous_action="one-hot")
    with pytest.raises(ValueError, match="previous_action must be one of"):
        EchoStateObservation(gym.make("CartPole-v1"), previous_action="onehot")
    with pytest.raises(ValueError, match="no velocity entries are known for 'CartPole-v0'"):
        MaskVelocity(gym.make("CartPole-v0"))


def test_mask_velocity_zeroes_the_zoo_entries():
    env = MaskVelocity(gym.make("CartPole-v1"))
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        obs, *_ = env.step(1)
    assert obs[1] == 0 and obs[3] == 0 and obs[0] != 0 and obs[2] != 0


def test_input_normalisation_leaves_unbounded_and_huge_bounds_alone():
    space = gym.spaces.Box(
        np.array([-2.0, -np.inf, -3.4e38, 0.0]), np.array([4.0, np.inf, 3.4e38, 1.0])
    )
    center, scale = input_normalisation(space)
    np.testing.assert_array_equal(center, [1.0, 0.0, 0.0, 0.5])
    np.testing.assert_array_equal(scale, [3.0, 1.0, 1.0, 0.5])


def test_sb3_ppo_and_sac_train_on_wrapped_envs():
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_util import make_vec_env

    vec = make_vec_env(
        "CartPole-v1",
        n_envs=2,
        seed=0,
        wrapper_class=lambda e: EchoStateObservation(MaskVelocity(e), 16),
    )
    ppo = sb3.PPO("MlpPolicy", vec, n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu")
    ppo.learn(128)
    assert ppo.observation_space.shape == (4 + 16,)
    env = EchoStateObservation(MaskVelocity(gym.make("Pendulum-v1")), 16, previous_action="value")
    sac = sb3.SAC("MlpPolicy", env, learning_starts=32, batch_size=16, seed=0, device="cpu")
    sac.learn(64)
    action, _ = sac.predict(env.reset(seed=0)[0], deterministic=True)
    assert env.action_space.contains(action)


def test_a_restored_vector_wrapper_restarts_the_elements_it_was_about_to():
    vec = gym.make_vec("CartPole-v1", 2, vectorization_mode="sync")
    env = VectorEchoStateObservation(vec, 16)
    env.reset(seed=0)
    ended = np.zeros(2, bool)
    while not ended.any():
        _, _, terminated, truncated, _ = env.step(np.ones(2, dtype=np.int64))
        ended = terminated | truncated
    saved = env.state_dict()
    fresh = VectorEchoStateObservation(vec, 16)
    fresh.load_state_dict(saved)
    obs, *_ = fresh.step(np.zeros(2, dtype=np.int64))  # the NEXT_STEP reset of the ended ones
    rows = np.flatnonzero(ended)
    np.testing.assert_array_equal(obs[rows, 4:], fresh.update.start(obs[rows, :4]))
    assert (
        "EchoStateObservation" in EchoStateObservation(gym.make("CartPole-v1"), 16).spec.to_json()
    )
