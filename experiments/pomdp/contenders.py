"""The suite's contenders: PPO with reservoir memory, PPO with four stacked frames, PPO
without memory, sb3-contrib's RecurrentPPO (an LSTM), and the ESN_lr agent where actions
are discrete — each trained for a task's steps and scored by deterministic episodes.

Every PPO contender takes the task's settings (the Zoo's where it has them: its PPO
settings, environments and reward normalisation) and normalises observations
(``VecNormalize``); RecurrentPPO adds the Zoo's LSTM policy (64 units, separate critic
LSTM; the task's own where the Zoo's entry has one). sb3-contrib has no GRU core, and no
other recurrent PPO is installed: the suite has no GRU contender.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import gymnasium
import numpy as np
import torch

from rl.wrappers import EchoStateObservation

from .tasks import Task

MEMORY = dict(hidden_size=100, spectral_radius=0.9, leak_rate=0.5, input_scale=1.0)
FRAMES = 4
LSTM_POLICY = dict(
    ortho_init=False,
    activation_fn=torch.nn.ReLU,
    lstm_hidden_size=64,
    enable_critic_lstm=True,
    net_arch=dict(pi=[64], vf=[64]),
)
AGENT = dict(hidden_size=200, horizon=100, window=20_000, fit_every=1000, ridge=1e-6)
CONTENDERS = ("ppo-reservoir", "esn-agent", "recurrent-ppo", "ppo-frames", "ppo")
RESERVOIR_CONTENDERS = ("ppo-reservoir", "esn-agent")


def applies(contender: str, task: Task) -> bool:
    """Whether ``contender`` plays ``task`` (the ESN_lr agent needs discrete actions)."""
    return contender != "esn-agent" or task.discrete


def observation_wrapper(contender: str, task: Task) -> Callable[[gymnasium.Env], gymnasium.Env]:
    """What a contender puts between the task and its policy (the echo state: ``MEMORY``,
    changed by the task's ``memory``)."""
    if contender == "ppo-reservoir":
        return lambda env: EchoStateObservation(env, **{**MEMORY, **task.memory})
    if contender == "ppo-frames":
        return lambda env: gymnasium.wrappers.FlattenObservation(
            gymnasium.wrappers.FrameStackObservation(env, FRAMES)
        )
    return lambda env: env


def _schedules(settings: dict) -> dict:
    """The Zoo's ``"lin_x"`` strings as linearly decaying schedules."""
    out = dict(settings)
    for name in ("learning_rate", "clip_range"):
        value = out.get(name)
        if isinstance(value, str) and value.startswith("lin_"):
            start = float(value[4:])
            out[name] = lambda remaining, start=start: remaining * start
    return out


class Learner:
    """A contender on a task: ``learn(steps, checkpoint)``, then ``policy(obs, state,
    start)`` for evaluation episodes."""

    def __init__(self, contender: str, task: Task, seed: int, steps: int) -> None:
        self.contender, self.task, self.seed = contender, task, seed
        self.wrap = observation_wrapper(contender, task)
        self.normaliser = None
        if contender == "esn-agent":
            from rl.agents import ESNAgent
            from rl.agents.esn_agent import EPSILON_SWITCHES, EPSILON_VALUES

            switches = [fraction * steps for fraction in EPSILON_SWITCHES]

            def epsilon(step: int) -> float:  # the agent's default, over all the steps
                return EPSILON_VALUES[sum(step >= s for s in switches)]

            self.model = ESNAgent(task.make(), seed=seed, epsilon=epsilon, **AGENT)
            return
        from stable_baselines3.common.env_util import make_vec_env
        from stable_baselines3.common.vec_env import VecNormalize

        make = task.make
        env = make_vec_env(lambda: self.wrap(make()), n_envs=task.envs, seed=seed)
        self.env = VecNormalize(
            env, norm_obs=True, norm_reward=task.normalize_reward, gamma=task.ppo["gamma"]
        )
        self.normaliser = self.env
        settings = _schedules(task.ppo)
        if contender == "recurrent-ppo":
            from sb3_contrib import RecurrentPPO

            self.model = RecurrentPPO(
                "MlpLstmPolicy", self.env, seed=seed, device="cpu",
                policy_kwargs=task.lstm_policy or LSTM_POLICY, **settings,
            )  # fmt: skip
        else:
            from stable_baselines3 import PPO

            self.model = PPO("MlpPolicy", self.env, seed=seed, device="cpu", **settings)

    @property
    def steps_taken(self) -> int:
        """Environment steps trained so far (PPO rounds up to whole rollouts)."""
        return int(self.model.num_timesteps)

    def learn(self, steps: int) -> None:
        if self.contender == "esn-agent":
            self.model.learn(steps)  # a later call continues
        else:
            self.model.learn(steps, reset_num_timesteps=False)

    def policy(self, obs, state, start: bool):
        if self.normaliser is not None:
            obs = self.normaliser.normalize_obs(obs[None])[0]
        if self.contender in ("recurrent-ppo", "esn-agent"):
            action, state = self.model.predict(
                obs, state=state, episode_start=np.array([start]), deterministic=True
            )
            return action, state
        action, _ = self.model.predict(obs, deterministic=True)
        return action, None


def evaluate(learner: Learner, episodes: int, seed: int) -> list[float]:
    """Returns of ``episodes`` deterministic episodes on a fresh environment."""
    env = learner.wrap(learner.task.make())
    returns = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        state, start, total, done = None, True, 0.0, False
        while not done:
            action, state = learner.policy(obs, state, start)
            obs, reward, terminated, truncated, _ = env.step(action)
            total, start = total + float(reward), False
            done = terminated or truncated
        returns.append(total)
    env.close()
    return returns


def run(contender: str, task: Task, seed: int, *, steps: int, checkpoints: int = 5,
        episodes: int = 10, checkpoint_episodes: int = 3) -> dict:  # fmt: skip
    """Train ``contender`` on ``task`` for ``steps`` steps in ``checkpoints`` equal parts,
    with a short evaluation after each (the sample-efficiency curve) and a full one at
    the end. Wall and process (core) seconds exclude the evaluations."""
    torch.set_num_threads(1)
    learner = Learner(contender, task, seed, steps)
    curve, wall, cpu = [], 0.0, 0.0
    bounds = [steps * (k + 1) // checkpoints for k in range(checkpoints)]
    done = 0
    for bound in bounds:
        w0, c0 = time.perf_counter(), time.process_time()
        learner.learn(bound - done)
        wall += time.perf_counter() - w0
        cpu += time.process_time() - c0
        done = bound
        if bound < steps:
            score = evaluate(learner, checkpoint_episodes, seed=10_000 + 100 * seed)
            curve.append((bound, float(np.mean(score))))
    returns = evaluate(learner, episodes, seed=20_000 + 100 * seed)
    curve.append((steps, float(np.mean(returns))))
    return dict(
        task=task.name, contender=contender, seed=seed, steps=steps,
        steps_taken=learner.steps_taken,
        score=float(np.mean(returns)), returns=returns, curve=curve,
        wall_seconds=wall, core_seconds=cpu,
    )  # fmt: skip
