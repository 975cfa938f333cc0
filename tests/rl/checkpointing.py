"""Short training runs for the checkpoint tests; also run as a script in a fresh process:

python -m tests.rl.checkpointing KIND CHECKPOINT OUT [--interrupt-at STEP]
"""

import argparse

import torch

from rl.critics import ESNCritic, FNNCritic, TableCritic
from rl.envs import ModifiedMountainCar, MountainCar
from rl.schedules import PiecewiseConstant
from rl.trainers import Exploration, FiniteHorizonTrainer, SarsaTrainer

STEPS, EVERY = 2500, 500
RESTARTS = (0, 1700)


def make(kind: str):
    """(trainer, shaping) of a short run that exercises the trainer's whole state."""
    epsilon = PiecewiseConstant.switched_at([0.5, 0.2], [1500])
    if kind in ("esn-lr", "esn-lr-exponential"):  # row buffer, windowed statistics,
        # rest-state table, held actions; the exponential window's running total
        env = MountainCar(3, seed=4)
        critic = ESNCritic(
            3, 20, density=0.2, episode_start="rest", rest_grid=(-1.2, 0.5, 21), seed=4
        )
        trainer = FiniteHorizonTrainer(
            env,
            critic,
            Exploration(epsilon, hold=5),
            horizon=10,
            window=1000,
            fit_every=300,
            window_shape="exponential" if kind == "esn-lr-exponential" else "sliding",
            ridge=1e-3,
            seed=4,
        )
        return trainer, {"x_goal": PiecewiseConstant.switched_at([0.0, 0.5], [1000])}
    if kind == "fnn-mmcp":  # the pending SARSA transition, goal counters, shaping
        env = ModifiedMountainCar(3, seed=2, observe="full", goal_low=-0.35, goal_high=0.0)
        critic = FNNCritic(3, 8, seed=2)
        trainer = SarsaTrainer(
            env, critic, Exploration(epsilon, hold=3), rate=1.0, gamma=0.95, seed=2
        )
        return trainer, {"goal_steps": PiecewiseConstant.switched_at([1, 2], [1200])}
    env = MountainCar(3, seed=1, observe="full")
    greedy = Exploration(PiecewiseConstant((0.0,), ()))  # the optimistic Q₀ = 0 explores
    trainer = SarsaTrainer(env, TableCritic(3), greedy, rate=0.5, seed=1)
    return trainer, {"x_goal": PiecewiseConstant.switched_at([-0.2, 0.5], [1200])}


class Interrupted(Exception):
    pass


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("kind")
    parser.add_argument("checkpoint")
    parser.add_argument("out")
    parser.add_argument("--interrupt-at", type=int, default=None)
    parser.add_argument("--resume", action="store_true")
    args = parser.parse_args()
    trainer, shaping = make(args.kind)
    if args.resume:
        trainer.load_checkpoint(args.checkpoint)
    if args.interrupt_at is not None:
        step = trainer.step

        def interrupting(t, obs):
            if t == args.interrupt_at:
                raise Interrupted(f"stopped at step {t}")
            return step(t, obs)

        trainer.step = interrupting
    try:
        records = trainer.run(
            STEPS, RESTARTS, shaping, checkpoint=args.checkpoint, checkpoint_every=EVERY
        )
    except Interrupted:
        return
    torch.save({"records": records, "critic": trainer.critic.state_dict()}, args.out)


if __name__ == "__main__":
    main()
