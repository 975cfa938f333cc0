"""TorchRL's PPO with reservoir memory on CartPole-v1 without velocities.

    pip install -e ".[gym,torchrl]"
    python examples/torchrl_ppo_memory.py                  # 50k frames (~2 min)

:class:`rl.wrappers.torchrl.EchoStateTransform` writes the echo state of the observations
so far into every tensordict (``"echo_state"``), restarted where ``"_reset"`` says an
episode starts; ``CatTensors`` joins it to the observation for the policy's and the value
function's MLPs. Everything else is TorchRL's own PPO (its tutorial's recipe): a collector,
GAE, the clipped loss, minibatches from a replay buffer.
"""

from __future__ import annotations

import argparse

import gymnasium
import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement
from torchrl.envs import CatTensors, Compose, DoubleToFloat, GymWrapper, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, ProbabilisticActor, ValueOperator
from torchrl.modules.distributions import OneHotCategorical
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from rl.wrappers import MaskVelocity
from rl.wrappers.torchrl import EchoStateTransform

try:
    from torchrl.collectors import Collector
except ImportError:  # torchrl before 0.15
    from torchrl.collectors import SyncDataCollector as Collector

# ---------------------------------------------------------------- hyperparameters
FRAMES = 50_000
FRAMES_PER_BATCH = 1000
EPOCHS, MINIBATCH = 10, 250
LEARNING_RATE = 1e-3
GAMMA, GAE_LAMBDA, CLIP, ENTROPY = 0.98, 0.8, 0.2, 1e-3
HIDDEN = 64  # the MLPs' width
MEMORY = dict(hidden_size=100, spectral_radius=0.9, leak_rate=0.5)


def make_env(seed: int) -> TransformedEnv:
    base = GymWrapper(MaskVelocity(gymnasium.make("CartPole-v1")))
    env = TransformedEnv(
        base,
        Compose(
            DoubleToFloat(),
            EchoStateTransform.for_env(base, **MEMORY),
            CatTensors(["observation", "echo_state"], "memory_observation", del_keys=False),
        ),
    )
    env.set_seed(seed)
    return env


def make_agent(env: TransformedEnv):
    size = env.observation_spec["memory_observation"].shape[-1]
    actions = env.action_spec.shape[-1]
    logits = TensorDictModule(
        MLP(
            in_features=size,
            out_features=actions,
            num_cells=[HIDDEN, HIDDEN],
            activation_class=nn.Tanh,
        ),
        in_keys=["memory_observation"],
        out_keys=["logits"],
    )
    policy = ProbabilisticActor(
        logits,
        in_keys=["logits"],
        spec=env.action_spec,
        distribution_class=OneHotCategorical,
        return_log_prob=True,
    )
    value = ValueOperator(
        MLP(in_features=size, out_features=1, num_cells=[HIDDEN, HIDDEN], activation_class=nn.Tanh),
        in_keys=["memory_observation"],
    )
    return policy, value


def train(seed: int, frames: int = FRAMES):
    torch.manual_seed(seed)
    torch.set_num_threads(1)
    env = make_env(seed)
    policy, value = make_agent(env)
    collector = Collector(env, policy, frames_per_batch=FRAMES_PER_BATCH, total_frames=frames)
    buffer = ReplayBuffer(
        storage=LazyTensorStorage(FRAMES_PER_BATCH), sampler=SamplerWithoutReplacement()
    )
    advantage = GAE(gamma=GAMMA, lmbda=GAE_LAMBDA, value_network=value)
    loss = ClipPPOLoss(policy, value, clip_epsilon=CLIP, entropy_coeff=ENTROPY)
    optimiser = torch.optim.Adam(loss.parameters(), LEARNING_RATE)
    for batch in collector:
        for _ in range(EPOCHS):
            with torch.no_grad():
                advantage(batch)
            buffer.extend(batch.reshape(-1))
            for _ in range(FRAMES_PER_BATCH // MINIBATCH):
                parts = loss(buffer.sample(MINIBATCH))
                total = parts["loss_objective"] + parts["loss_critic"] + parts["loss_entropy"]
                optimiser.zero_grad()
                total.backward()
                nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
                optimiser.step()
    collector.shutdown()
    return policy


def evaluate(policy, seed: int, episodes: int = 5) -> float:
    env = make_env(seed)
    returns = []
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        for _ in range(episodes):
            rollout = env.rollout(500, policy)
            returns.append(float(rollout["next", "reward"].sum()))
    return sum(returns) / len(returns)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=FRAMES)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    policy = train(args.seed, args.frames)
    score = evaluate(policy, 10_000 + args.seed)
    print(f"TorchRL PPO + echo state: mean return {score:.1f} of 500 after {args.frames} frames")


if __name__ == "__main__":
    main()
