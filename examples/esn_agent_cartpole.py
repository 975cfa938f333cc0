"""ESN_lr as a Stable-Baselines3-style agent on a Gymnasium task: CartPole-v1 without
velocities.

    pip install -e ".[gym]"
    python examples/esn_agent_cartpole.py                  # 50k steps (~40 s)
    python examples/esn_agent_cartpole.py --steps 100000 --tensorboard runs/agent

:class:`rl.agents.ESNAgent` is the library's ESN_lr (a reservoir critic whose readout is
refitted in closed form to finite-horizon returns every 1000 steps, ε-greedy actions) with
sb3's interface: ``learn``, ``predict(obs, state, episode_start)``, ``save``/``load``. It
reads (x, θ) of the masked observation (``observe=[0, 2]``): the velocities are the
reservoir's to infer. The score is the mean return of greedy episodes through ``predict``.
"""

from __future__ import annotations

import argparse

import gymnasium
import numpy as np
import torch

from rl.agents import ESNAgent
from rl.wrappers import MaskVelocity

# ---------------------------------------------------------------- hyperparameters
STEPS = 50_000
AGENT = dict(
    hidden_size=200,  # N, reservoir units
    horizon=100,  # h: the readout predicts the next h rewards
    window=20_000,  # the readout is fitted on the last 20k steps
    fit_every=1000,
    ridge=1e-6,
    observe=[0, 2],  # (x, θ): MaskVelocity zeroes the velocities anyway
)
EVAL_EPISODES = 10


def evaluate(agent: ESNAgent, seed: int, episodes: int = EVAL_EPISODES) -> float:
    env = MaskVelocity(gymnasium.make("CartPole-v1"))
    returns = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        state, total, done = None, 0.0, False
        while not done:
            action, state = agent.predict(obs, state)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += reward
            done = terminated or truncated
        returns.append(total)
    return float(np.mean(returns))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=STEPS)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tensorboard", default=None, help="a TensorBoard folder")
    args = parser.parse_args()
    torch.set_num_threads(1)
    env = MaskVelocity(gymnasium.make("CartPole-v1"))
    agent = ESNAgent(env, seed=args.seed, tensorboard_log=args.tensorboard, **AGENT)
    agent.learn(args.steps, progress_bar=True)
    score = evaluate(agent, seed=10_000 + args.seed)
    print(f"ESNAgent: mean return {score:.1f} of 500 after {args.steps} steps")


if __name__ == "__main__":
    main()
