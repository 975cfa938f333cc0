"""What an RL user picks today for a partially observed task: sb3-contrib's RecurrentPPO
(LSTM policy) on the angles-only Acrobot, the position-only Modified Mountain Car and
CartPole-v1 without velocities, given the environment steps ESN_lr gets, scored as ESN_lr
is scored.

    pip install -e ".[peers]"
    python benchmarks/recurrent_ppo.py acrobot --seeds 0 1 2 3 4 --json ppo.json
    python benchmarks/recurrent_ppo.py modified-mountain-car --seeds 0 1 2
    python benchmarks/recurrent_ppo.py cartpole --seeds 0 1 2

Hyperparameters are the RL Zoo's ``ppo_lstm.yml``: its ``Acrobot-v1`` entry for Acrobot
(16 envs, n_steps 256, GAE λ 0.94, γ 0.99, 4 epochs, observations normalised) and its
``MountainCarNoVel-v0`` entry for the Modified Mountain Car (16 envs, n_steps 16, GAE λ
0.98, γ 0.99, 4 epochs, normalised); the Zoo has none for the Modified Mountain Car itself.
By default both train at the final goal (height 1; T_goal = 10) from the start: goal
shaping is the thesis's device, not the RL user's. ``--shaping`` gives RecurrentPPO the
shaping ESN_lr trains with (the thesis's height or T_goal schedule, on the fraction of the
training steps taken: a callback sets every env's goal). Rewards are the environments' own,
−1 per step.

Score: after ``--steps`` training steps (ESN_lr's whole schedule: 170k for Acrobot, 155k
for the Modified Mountain Car), the deterministic policy runs for ``--eval-steps`` steps
(20k / 15k: ESN_lr's scored ε = 0 segment) and its goals give steps per goal.
``--eval-steps-per-env N`` goes on evaluating until every env has run N steps and scores
that too (``long_eval``): the 20k steps of all envs together end 16 episodes unfinished,
where ESN_lr's scored segment ends one. ``--stochastic`` scores the policy sampling its
actions too, over as many steps; with ``--shaping`` the training's goals per 1000 steps at
each goal of the schedule are kept (``training_by_goal``).

Seeds run as separate processes are read back together, and tested against ESN_lr's
trials (a ``python -m experiments.chapter6 … --json`` file), by

    python benchmarks/recurrent_ppo.py acrobot --summarise ppo_*.json --against esn.json
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import time
from pathlib import Path

import gymnasium
import numpy as np
import torch

import rl.envs.gym  # noqa: F401  (registers the TorchESN environments)
from rl.schedules import ACROBOT_HEIGHT, MODIFIED_MOUNTAIN_CAR_GOAL_STEPS


def _seeds_module():
    """``recurrent_ppo_seeds.py`` beside this script (the benchmarks are scripts, not a
    package)."""
    path = Path(__file__).with_name("recurrent_ppo_seeds.py")
    spec = importlib.util.spec_from_file_location("recurrent_ppo_seeds", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


seed_report = _seeds_module()  # report, totals, summarise, against_esn

PROBLEMS = {
    "acrobot": dict(
        env_id="TorchESN/Acrobot-v0",
        env_kwargs=dict(observe="angles", height=1.0),
        steps=170_000,
        eval_steps=20_000,
        ppo=dict(n_steps=256, gae_lambda=0.94, gamma=0.99, n_epochs=4, ent_coef=0.0),
        shaping=("height", ACROBOT_HEIGHT),
    ),
    "modified-mountain-car": dict(
        env_id="TorchESN/ModifiedMountainCar-v0",
        env_kwargs=dict(observe="position", goal_steps=10),
        steps=155_000,
        eval_steps=15_000,
        ppo=dict(n_steps=16, gae_lambda=0.98, gamma=0.99, n_epochs=4, ent_coef=0.0),
        shaping=("goal_steps", MODIFIED_MOUNTAIN_CAR_GOAL_STEPS),
    ),
    # Gymnasium's own CartPole-v1 seen through (x, θ): the RL Zoo's CartPoleNoVel-v1 and its
    # tuned ppo_lstm entry (8 envs, n_steps 32, batch 256, 20 epochs, GAE λ 0.8, γ 0.98,
    # linearly decaying rate 1e-3 and clip 0.2, LSTM 64 for actor and critic, observations
    # normalised, rewards not). Scored as experiments.cartpole scores ESN_lr: steps per
    # fall (a termination, not the 500-step truncation) over the evaluation, capped at 500.
    "cartpole": dict(
        env_id="CartPole-v1",
        env_kwargs={},
        steps=100_000,
        eval_steps=10_000,
        envs=8,
        norm_reward=False,
        mask=(0, 2),
        ppo=dict(
            n_steps=32,
            batch_size=256,
            gae_lambda=0.8,
            gamma=0.98,
            n_epochs=20,
            ent_coef=0.0,
            learning_rate="lin_0.001",
            clip_range="lin_0.2",
            policy_kwargs=dict(
                ortho_init=False,
                activation="relu",
                lstm_hidden_size=64,
                enable_critic_lstm=True,
                net_arch=dict(pi=[64], vf=[64]),
            ),
        ),
        shaping=None,
        cap=500,
    ),
}
N_ENVS = 16


def _ppo_kwargs(problem: dict) -> dict:
    """The problem's RecurrentPPO settings, the Zoo's "lin_x" strings as linear schedules."""
    kwargs = dict(problem["ppo"])
    for name in ("learning_rate", "clip_range"):
        value = kwargs.get(name)
        if isinstance(value, str) and value.startswith("lin_"):
            start = float(value[4:])
            kwargs[name] = lambda remaining, start=start: remaining * start
    if "policy_kwargs" in kwargs:
        policy = dict(kwargs["policy_kwargs"])
        if policy.pop("activation", None) == "relu":
            policy["activation_fn"] = torch.nn.ReLU
        kwargs["policy_kwargs"] = policy
    return kwargs


def make_vec_env(problem: dict, seed: int):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    def make(rank):
        def thunk():
            env = gymnasium.make(problem["env_id"], **problem["env_kwargs"])
            if problem.get("mask") is not None:
                env = _masked(env, list(problem["mask"]))
            env.reset(seed=seed * 1000 + rank)
            return env

        return thunk

    vec = DummyVecEnv([make(rank) for rank in range(problem.get("envs", N_ENVS))])
    return VecNormalize(vec, norm_obs=True, norm_reward=problem.get("norm_reward", True))


def _masked(env, keep: list[int]):
    """The env observed through the entries ``keep`` of its observation."""
    from gymnasium.spaces import Box
    from gymnasium.wrappers import TransformObservation

    space = env.observation_space
    box = Box(space.low[keep], space.high[keep], dtype=space.dtype)
    return TransformObservation(env, lambda obs: obs[keep], box)


def shaping_callback(problem: dict, vec, steps: int):
    """Sets every env's goal from the problem's schedule at the fraction of ``steps`` taken
    (the schedule is in one ESN_lr trial's steps; ESN_lr's run is ``problem["steps"]``), and
    counts the training's goals and steps at each goal in ``stages``."""
    from stable_baselines3.common.callbacks import BaseCallback

    name, schedule = problem["shaping"]
    envs = [env.unwrapped.env for env in vec.envs]  # the batched environments inside

    class Shaping(BaseCallback):
        def _init_callback(self) -> None:
            self.stages = {}

        def _on_step(self) -> bool:
            value = schedule(self.num_timesteps * problem["steps"] // steps)
            if getattr(envs[0], name) != value:
                for env in envs:
                    setattr(env, name, value)
            stage = self.stages.setdefault(str(value), {"steps": 0, "goals": 0})
            stage["steps"] += len(envs)
            stage["goals"] += sum(
                bool(done) and not info.get("TimeLimit.truncated", False)
                for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True)
            )
            return True

    return Shaping()


def _evaluate(model, env, eval_steps: int, total: int, deterministic: bool):
    """Runs the policy from a reset for ``total`` steps of all envs together; returns the
    goals, goal-episode lengths and steps at ``eval_steps`` and at ``total``."""
    obs = env.reset()
    envs = env.num_envs
    state, starts = None, np.ones(envs, dtype=bool)
    goals, taken, lengths, running = 0, 0, [], np.zeros(envs, dtype=int)
    scored = None
    while taken < total:
        if scored is None and taken >= eval_steps:
            scored = (goals, list(lengths), taken)
        action, state = model.predict(
            obs, state=state, episode_start=starts, deterministic=deterministic
        )
        obs, _, dones, infos = env.step(action)
        taken += envs
        running += 1
        for i, (done, info) in enumerate(zip(dones, infos, strict=True)):
            if done and not info.get("TimeLimit.truncated", False):
                goals += 1
                lengths.append(int(running[i]))
            if done:
                running[i] = 0
        starts = dones
    return scored or (goals, lengths, taken), (goals, lengths, taken)


def _long_score(goals: int, lengths: list, taken: int) -> dict:
    return {
        "steps": taken,
        "goals": goals,
        "goals_per_1000_steps": 1000.0 * goals / taken,
        "mean_goal_episode": float(np.mean(lengths)) if lengths else None,
    }


def train_and_score(
    problem_name: str,
    seed: int,
    steps: int,
    eval_steps: int,
    shaping: bool = False,
    eval_steps_per_env: int | None = None,
    stochastic: bool = False,
) -> dict:
    """Trains one seed and scores its deterministic policy over ``eval_steps`` steps of all
    envs together. With ``eval_steps_per_env`` the same evaluation goes on until every env
    has run that many steps, and ``long_eval`` scores the whole of it: the protocol's score
    leaves one unfinished episode per env (16 in 20k steps, against one in ESN_lr's scored
    segment), which a longer evaluation makes negligible. With ``stochastic`` the policy
    sampling its actions is scored too, over the same steps (``stochastic_eval``)."""
    from sb3_contrib import RecurrentPPO

    torch.set_num_threads(1)
    problem = PROBLEMS[problem_name]
    env = make_vec_env(problem, seed)
    model = RecurrentPPO("MlpLstmPolicy", env, seed=seed, verbose=0, **_ppo_kwargs(problem))
    callback = shaping_callback(problem, env.venv, steps) if shaping else None
    start = time.perf_counter()
    model.learn(total_timesteps=steps, callback=callback)
    train_seconds = time.perf_counter() - start
    if shaping:  # scored at the final goal, as ESN_lr is
        name, schedule = problem["shaping"]
        for inner in env.venv.envs:
            setattr(inner.unwrapped.env, name, schedule.values[-1])

    env.training, env.norm_reward = False, False  # frozen normalisation for evaluation
    total = max(eval_steps, (eval_steps_per_env or 0) * env.num_envs)
    (goals, lengths, taken), whole = _evaluate(model, env, eval_steps, total, True)
    run = dict(seed=seed, train_steps=steps, eval_steps=taken, train_seconds=train_seconds)
    if callback is not None:
        run["training_by_goal"] = callback.stages
    if total > eval_steps:
        run["long_eval"] = _long_score(*whole)
    if stochastic:
        run["stochastic_eval"] = _long_score(*_evaluate(model, env, total, total, False)[1])
    if problem.get("cap") is not None:  # a fall is the episode's end, not its goal
        per_fall = min(problem["cap"], taken / goals) if goals else float(problem["cap"])
        return dict(run, falls=goals, steps_per_fall=per_fall)
    return dict(
        run,
        goals=goals,
        steps_per_goal=taken / goals if goals else float("inf"),
        goals_per_1000_steps=1000.0 * goals / taken,
        shortest_episode=min(lengths) if lengths else None,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("problem", choices=list(PROBLEMS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--eval-steps", type=int, default=None)
    parser.add_argument("--shaping", action="store_true", help="ESN_lr's goal shaping")
    parser.add_argument(
        "--integrator",
        choices=["rk4", "semi-implicit"],
        default=None,
        help="Acrobot only (default: the environment's, RK4)",
    )
    parser.add_argument(
        "--eval-steps-per-env",
        type=int,
        default=None,
        help="also score a longer evaluation: every env runs this many steps",
    )
    parser.add_argument(
        "--stochastic",
        action="store_true",
        help="also score the policy sampling its actions, over the same steps",
    )
    parser.add_argument("--json", default=None)
    parser.add_argument(
        "--summarise",
        nargs="+",
        metavar="JSON",
        default=None,
        help="train nothing: the seeds of earlier --json files of this problem, together",
    )
    parser.add_argument(
        "--against",
        metavar="JSON",
        default=None,
        help="ESN_lr's trials from `python -m experiments.chapter6 ... --json JSON`, tested "
        "against the seeds (Welch's t, Mann–Whitney U)",
    )
    args = parser.parse_args()
    if args.against and PROBLEMS[args.problem].get("cap") is not None:
        parser.error(
            f"--against tests goals per 1000 steps; {args.problem} is scored in steps per fall"
        )
    if args.summarise:
        seed_report.summarise(parser, args)
        return
    problem = PROBLEMS[args.problem]
    if args.integrator is not None:
        if args.problem != "acrobot":
            parser.error("--integrator applies to acrobot only")
        problem["env_kwargs"]["integrator"] = args.integrator  # every seed's environment
    steps = args.steps or problem["steps"]
    eval_steps = args.eval_steps or problem["eval_steps"]
    results = []
    shaped = f", shaped by {problem['shaping'][0]}" if args.shaping else ""
    print(f"RecurrentPPO on {problem['env_id']} {problem['env_kwargs']}: {steps} steps{shaped}")
    if args.shaping and problem["shaping"] is None:
        parser.error(f"{args.problem} has no shaping")
    for seed in args.seeds:
        r = train_and_score(
            args.problem,
            seed,
            steps,
            eval_steps,
            args.shaping,
            args.eval_steps_per_env,
            args.stochastic,
        )
        results.append(r)
        seed_report.report(r)
    seed_report.totals(results)
    if args.against:
        seed_report.against_esn(results, args.against)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                dict(config=vars(args), problem=problem, results=results), f, indent=1, default=str
            )


if __name__ == "__main__":
    main()
