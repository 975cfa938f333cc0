"""Chapter 6's figures of a run: goals per 1000 steps over the scored segment and the
steps per goal they make, the thesis's figures, and the yardstick of the same dynamics."""

from __future__ import annotations

import time
from dataclasses import dataclass

import torch

from rl.analysis import action_runs
from rl.optimal import acrobot_minimum_time, modified_mountain_car_optimum

from .problems import CHAPTER6, Problem, Run


@dataclass
class Score:
    """Goals per 1000 steps over the scored segment, per trial, and the thesis's figures."""

    ept: torch.Tensor  # (B,)

    @property
    def mean(self) -> float:
        return float(self.ept.mean())

    @property
    def best_tenth(self) -> float:
        k = max(1, round(0.1 * len(self.ept)))
        return float(self.ept.topk(k).values.mean())

    @property
    def best(self) -> float:
        return float(self.ept.max())

    @staticmethod
    def steps_per_goal(ept: float) -> float:
        return 1000.0 / ept if ept > 0 else float("inf")


def score(records: torch.Tensor, problem: Problem) -> Score:
    """Mean goals per 1000 steps over the last ``problem.scored`` steps, per trial."""
    return Score(problem.score(records))


# ch. 6.1.3 and 6.2.4, in steps per goal over the final segment
THESIS = {
    "modified-mountain-car": dict(mean=500.0, best_tenth=62.5, best=28.6),
    "acrobot": dict(mean=188.7, best_tenth=152.2, best=109.0, best_episode=87),
}


def yardstick(problem_name: str, env_kwargs: dict) -> dict:
    """The minimum steps per goal of the same dynamics at the final goal: value iteration
    with the goal counter as a state (MMCP), a beam search (Acrobot)."""
    if problem_name == "modified-mountain-car":
        final = CHAPTER6[problem_name].shaping["goal_steps"].values[-1]
        report = modified_mountain_car_optimum(150, goal_steps=final, **env_kwargs)
        return dict(steps=report.mean_steps, method=f"value iteration 150², T_goal {final}")
    # measured: 63 steps (semi-implicit), 60 (RK4), the least of five grid × beam settings
    report = acrobot_minimum_time(1.0, beam=10_000, resolution=0.1, **env_kwargs)
    runs = action_runs(torch.tensor(report.actions)[:, None])  # its runs of one torque
    return dict(
        steps=report.steps, method="beam search (cells 0.1 rad, beam 10⁴)", runs=int(runs[0])
    )


# greedy episodes from the start after training, for the policy trees (Fig. 6.4, 6.7)
EPISODE_CAP = {"modified-mountain-car": 1000, "acrobot": 2000}
STATE_NAMES = {"modified-mountain-car": ("x", "ẋ"), "acrobot": ("θ₁", "θ₂")}


def train_and_score(run: Run) -> tuple[Score, torch.Tensor, list[list[int]], float]:
    """A run's whole schedule, its shortest goal episode (``trainer.shortest_goal_episode``)
    and its goal episodes measured over the scored segment only: (the segment's
    :class:`Score`, the goal records, each trial's goal-episode lengths there, seconds)."""
    trainer, problem = run.trainer, run.problem
    start = time.perf_counter()
    trainer.run(problem.steps - problem.scored, problem.restarts, run.shaping)
    trainer.shortest_goal_episode.zero_()
    segment = trainer.record_episodes()
    records = trainer.run(problem.steps, problem.restarts, run.shaping)
    seconds = time.perf_counter() - start
    return score(records, problem), records, segment.per_trial(goals_only=True), seconds
