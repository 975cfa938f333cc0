"""Stable-Baselines3's PPO with reservoir memory on Pendulum-v1 without its velocity.

    pip install -e ".[gym,peers]"
    python examples/ppo_pendulum_memory.py               # 100k steps, one seed (~2 min)
    python examples/ppo_pendulum_memory.py --observe full     # the Markov reference
    python examples/ppo_pendulum_memory.py --observe masked   # memoryless on the masked task
    python examples/ppo_pendulum_memory.py --observe lstm     # sb3-contrib's RecurrentPPO

The RL Zoo's PendulumNoVel task: the angular velocity is zeroed
(:class:`rl.wrappers.MaskVelocity`), so (cos θ, sin θ) alone cannot say which way the
pendulum swings, and swinging it up and holding it needs that. The echo state of a
reservoir driven by the observations and the previous torque
(:class:`rl.wrappers.EchoStateObservation`, ``previous_action="value"``) is appended to
the observation. PPO's settings are the Zoo's tuned Pendulum-v1 ones (4 envs, n_steps
1024, γ 0.9, gSDE, observations normalised); the score is the mean return of deterministic
episodes (about −150 to −200 is swung up and held; a random policy returns about −1200).
``--observe lstm`` is the peer: sb3-contrib's RecurrentPPO on the masked observation with
the Zoo's PendulumNoVel-v1 settings (the same PPO ones, its LSTM policy below; the
``peers`` extra).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from rl.wrappers import EchoStateObservation, MaskVelocity

# ---------------------------------------------------------------- hyperparameters
STEPS = 100_000  # the Zoo's budget
N_ENVS = 4
PPO = dict(  # rl-zoo3 ppo.yml, Pendulum-v1
    n_steps=1024,
    gae_lambda=0.95,
    gamma=0.9,
    n_epochs=10,
    ent_coef=0.0,
    learning_rate=1e-3,
    clip_range=0.2,
    use_sde=True,
    sde_sample_freq=4,
)
MEMORY = dict(hidden_size=100, previous_action="value", spectral_radius=0.9, leak_rate=0.5)
LSTM_POLICY = dict(  # rl-zoo3 ppo_lstm.yml, PendulumNoVel-v1
    ortho_init=False,
    activation_fn=torch.nn.ReLU,
    lstm_hidden_size=64,
    enable_critic_lstm=True,
    net_arch=dict(pi=[64], vf=[64]),
)
EVAL_EPISODES = 10
OBSERVATIONS = ("memory", "masked", "full", "lstm")


def make_env(observe: str, seed: int = 0):
    """The wrapper for one run: its reservoir drawn from the run's seed (the evaluation
    environments take the same draw the policy was trained on)."""

    def make(env):
        if observe == "full":
            return env
        env = MaskVelocity(env)  # what "masked" and "lstm" observe
        return EchoStateObservation(env, **MEMORY, seed=seed) if observe == "memory" else env

    return make


def train(seed: int, steps: int = STEPS, observe: str = "memory"):
    """A trained PPO model, its VecNormalize statistics and its training seconds."""
    from stable_baselines3 import PPO as PPOModel
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(1)
    env = make_vec_env(
        "Pendulum-v1", n_envs=N_ENVS, seed=seed, wrapper_class=make_env(observe, seed)
    )
    env = VecNormalize(env, norm_obs=True, norm_reward=True, gamma=PPO["gamma"])
    if observe == "lstm":
        from sb3_contrib import RecurrentPPO

        model = RecurrentPPO(
            "MlpLstmPolicy", env, seed=seed, device="cpu", policy_kwargs=LSTM_POLICY, **PPO
        )
    else:
        model = PPOModel("MlpPolicy", env, seed=seed, device="cpu", **PPO)
    start = time.perf_counter()
    model.learn(steps)
    return model, env, time.perf_counter() - start


def evaluate(model, train_env, seed: int, observe: str = "memory", episodes=EVAL_EPISODES):
    """Mean return of deterministic episodes on fresh environments."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    env = make_vec_env(
        "Pendulum-v1", n_envs=1, seed=seed + 10_000, wrapper_class=make_env(observe, seed)
    )
    env = VecNormalize(env, norm_obs=True, norm_reward=False, training=False)
    env.obs_rms = train_env.obs_rms
    returns, total = [], 0.0
    obs = env.reset()
    state, start = None, np.ones(1, dtype=bool)  # the LSTM's state; unused by PPO's MLP
    while len(returns) < episodes:
        action, state = model.predict(obs, state=state, episode_start=start, deterministic=True)
        obs, reward, done, _ = env.step(action)
        total += float(reward[0])
        start = done
        if done[0]:
            returns.append(total)
            total = 0.0
    return float(np.mean(returns))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=STEPS)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--observe", choices=OBSERVATIONS, default="memory")
    args = parser.parse_args()
    model, env, seconds = train(args.seed, args.steps, args.observe)
    score = evaluate(model, env, args.seed, args.observe)
    learner = "RecurrentPPO" if args.observe == "lstm" else f"PPO ({args.observe})"
    print(f"{learner}: mean return {score:.1f} after {args.steps} steps ({seconds:.0f} s)")


if __name__ == "__main__":
    main()
