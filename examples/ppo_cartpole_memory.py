"""Stable-Baselines3's PPO with reservoir memory on CartPole-v1 without velocities.

    pip install -e ".[gym,peers]"
    python examples/ppo_cartpole_memory.py                 # 50k steps, one seed (~1 min)
    python examples/ppo_cartpole_memory.py --observe masked   # the same PPO, memoryless
    python examples/ppo_cartpole_memory.py --observe full     # the Markov reference

The RL Zoo's CartPoleNoVel task: the cart's and the pole's velocities are zeroed
(:class:`rl.wrappers.MaskVelocity`), so the observation (x, 0, θ, 0) does not say where
the pole is going. :class:`rl.wrappers.EchoStateObservation` appends the echo state of a
100-unit reservoir driven by the observations so far: a fixed random recurrent network
whose state holds the recent history, read by PPO's MLP like any other input — memory
without backpropagation through time. PPO's settings are the Zoo's tuned CartPole-v1 ones
(with its observation normalisation) but for the credit horizon — discount 0.99 and GAE λ
0.95 (sb3's defaults) over 64-step rollouts, where the Zoo has 0.98, 0.8 and 32: at half the
Zoo's budget its short horizon leaves most seeds short of the 500-step episode (chosen on
tuning seeds 2000–2019, none of those reported). Each episode's echo state starts at the
reservoir's rest state under its first observation, as if the cart had stood there for ever,
rather than at zero, whose start-up transient the policy must learn to read past (36 of 40
tuning seeds 4000–4039 at 500 against 28). The score is the mean return of deterministic
episodes (500 is the most an episode can return).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from rl.wrappers import EchoStateObservation, MaskVelocity

# ---------------------------------------------------------------- hyperparameters
STEPS = 50_000  # half the Zoo's budget
N_ENVS = 8
PPO = dict(  # rl-zoo3 ppo.yml, CartPole-v1, but for the horizon (see the docstring)
    n_steps=64,  # the Zoo's 32
    batch_size=256,
    gae_lambda=0.95,  # the Zoo's 0.8
    gamma=0.99,  # the Zoo's 0.98
    n_epochs=20,
    ent_coef=0.0,
)
LEARNING_RATE, CLIP_RANGE = 1e-3, 0.2  # decayed linearly to 0
MEMORY = dict(
    hidden_size=100,
    spectral_radius=0.9,
    leak_rate=0.5,
    input_scale=1.0,
    episode_start="rest",  # each episode from the rest state under its first observation
)
EVAL_EPISODES = 10
OBSERVATIONS = ("memory", "masked", "full")


def make_env(observe: str, seed: int = 0):
    """The wrapper for one run: its reservoir drawn from the run's seed (the evaluation
    environments take the same draw the policy was trained on)."""

    def make(env):
        if observe == "full":
            return env
        env = MaskVelocity(env)
        return EchoStateObservation(env, **MEMORY, seed=seed) if observe == "memory" else env

    return make


def train(seed: int, steps: int = STEPS, observe: str = "memory"):
    """A trained PPO model, its VecNormalize statistics and its training seconds."""
    from stable_baselines3 import PPO as PPOModel
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(1)
    env = make_vec_env(
        "CartPole-v1", n_envs=N_ENVS, seed=seed, wrapper_class=make_env(observe, seed)
    )
    env = VecNormalize(env, norm_obs=True, norm_reward=False)
    model = PPOModel(
        "MlpPolicy",
        env,
        learning_rate=lambda remaining: remaining * LEARNING_RATE,
        clip_range=lambda remaining: remaining * CLIP_RANGE,
        seed=seed,
        device="cpu",
        **PPO,
    )
    start = time.perf_counter()
    model.learn(steps)
    return model, env, time.perf_counter() - start


def evaluate(model, train_env, seed: int, observe: str = "memory", episodes=EVAL_EPISODES):
    """Mean return of deterministic episodes on fresh environments."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    env = make_vec_env(
        "CartPole-v1", n_envs=1, seed=seed + 10_000, wrapper_class=make_env(observe, seed)
    )
    env = VecNormalize(env, norm_obs=True, norm_reward=False, training=False)
    env.obs_rms = train_env.obs_rms
    returns, total = [], 0.0
    obs = env.reset()
    while len(returns) < episodes:
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, done, _ = env.step(action)
        total += float(reward[0])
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
    print(
        f"PPO ({args.observe}): mean return {score:.1f} of 500 after {args.steps} steps "
        f"({seconds:.0f} s)"
    )


if __name__ == "__main__":
    main()
