"""Screen reservoir settings of a chapter-6 recipe in one batch: every setting on the same
reservoir draws, paired against the recipe's own setting.

    python -m experiments.reservoir_screen acrobot --reservoirs 12 --seed 1000 \\
        --variant spectral_radius=0.6 --variant input_scale=0.3 \\
        --variant leak_rate=0.7,input_scale=0.3

:class:`torch_esn.Reservoir` takes the spectral radius α, the input scale σ_in and the leak
rate λ per instance, so S settings × K reservoirs are one batch of S·K trials (nothing loops
over settings). Trial s·K + k of the batch is setting s on reservoir draw k (seed
``seed + k``: the same unit-radius W₀ and input basis V under every setting, scaled by that
setting's α and σ_in); its environment's and exploration's streams are those of a trial
seeded ``seed + s·K + k``. For a voting recipe a trial is an agent, draw k its P members
(seeds (seed + k)·P + p), and a setting applies to all of them. The recipe's own setting is
row 0, and every other row is compared with it draw by draw (paired t-test and Wilcoxon's
signed-rank test on the per-draw goals per 1000 steps of the scored segment).

Screen on seeds that are not reported (the harnesses report seeds 0 … 149), then score the
chosen setting with :mod:`experiments.chapter6`.
"""

from __future__ import annotations

import argparse
import json
import resource
import time

import torch

from rl.critics import VotingCritic
from rl.metrics import compare_paired
from torch_esn.coefficients import COEFFICIENTS, coefficient_changes

from .problems import CHAPTER6, build
from .recipe import describe, parse_variant
from .recipes import RECIPES
from .scoring import score


def recipe_setting(problem_name: str, recipe_name: str) -> dict[str, float]:
    """The recipe's α, σ_in and λ, read from the reservoir it builds (so the critic's
    defaults and the thesis's λ = Δt / C are not restated here)."""
    critic = build(problem_name, RECIPES[problem_name][recipe_name], 1).trainer.critic
    reservoir = (critic.members if isinstance(critic, VotingCritic) else critic).reservoir
    return {name: float(getattr(reservoir, name)[0]) for name in COEFFICIENTS}


def build_screen(
    problem_name: str,
    recipe_name: str,
    changes: list[dict[str, float]],
    reservoirs: int,
    seed: int,
    *,
    scale: float = 1.0,
):
    """The recipe's setting and each of ``changes`` (merged into it) on ``reservoirs`` draws
    as one trainer of S·K trials: (the :class:`~experiments.problems.Run`, the S settings)."""
    recipe = RECIPES[problem_name][recipe_name]
    if recipe.critic not in ("esn", "esn-vote"):
        raise ValueError(f"recipe {recipe_name!r} has no ESN critic ({recipe.critic!r})")
    if "member_settings" in recipe.critic_kwargs:  # they would override every setting screened
        raise ValueError(
            f"recipe {recipe_name!r} gives its members settings of their own "
            f"(member_settings); a screen sets one setting for all of an agent's members"
        )
    members = recipe.critic_kwargs.get("population", 1)  # a voting agent's members share it
    base = recipe_setting(problem_name, recipe_name)
    settings = [base] + [{**base, **change} for change in changes]
    K = reservoirs
    per_trial = {
        name: [s[name] for s in settings for _ in range(K * members)] for name in COEFFICIENTS
    }
    screened = recipe.but(critic_kwargs=coefficient_changes(per_trial))
    run = build(
        problem_name,
        screened,
        len(settings) * K,
        seed=seed,
        scale=scale,
        reservoir_seed=[seed + k for _ in settings for k in range(K)],
    )
    return run, settings


def train(run, settings: list[dict[str, float]]) -> dict:
    """Train a screen's batch (:func:`build_screen`) over the whole schedule: the settings
    and the per-draw scores, (S, K) goals per 1000 steps of the scored segment."""
    start = time.perf_counter()
    records, _ = run.train()
    return dict(
        settings=settings,
        ept=score(records, run.problem).ept.reshape(len(settings), -1).tolist(),
        seconds=time.perf_counter() - start,
        peak_rss_gb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
    )


def report(result: dict) -> list[str]:
    """A line per setting: goals per 1000 steps (mean ± sd), steps per goal of the mean,
    draws never at the goal, and the paired difference from row 0."""
    ept = torch.tensor(result["ept"], dtype=torch.float64)
    lines = []
    for s, setting in enumerate(result["settings"]):
        row = ept[s]
        mean = float(row.mean())
        text = describe(setting)
        line = (
            f"{text:<58} {mean:5.2f} ± {float(row.std()):4.2f} goals/1000 "
            f"({1000 / mean if mean > 0 else float('inf'):6.1f} steps per goal), "
            f"{int((row == 0).sum())} never"
        )
        if s > 0:
            c = compare_paired(row, ept[0])
            line += (
                f"; − row 0: {c['difference']:+.2f} ± {c['standard_error']:.2f}, "
                f"t p = {c['t_p']:.2g}, Wilcoxon p = {c['wilcoxon_p']:.2g}"
            )
        lines.append(line)
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("problem", choices=list(CHAPTER6))
    parser.add_argument("--recipe", default="esn-lr")
    parser.add_argument(
        "--variant",
        dest="changes",
        action="append",
        default=[],
        metavar="NAME=VALUE[,NAME=VALUE…]",
        help="a row of reservoir coefficients (spectral_radius, input_scale, leak_rate), in "
        "--change's syntax; repeatable",
    )
    parser.add_argument("--reservoirs", type=int, default=12, help="draws per setting")
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--scale", type=float, default=1.0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    if args.recipe not in RECIPES[args.problem]:
        parser.error(f"--recipe {args.recipe!r}: choose from {list(RECIPES[args.problem])}")
    if args.reservoirs < 2:
        parser.error(f"--reservoirs must be at least 2 (to pair), got {args.reservoirs}")
    try:
        changes = [parse_variant(text) for text in args.changes]
    except ValueError as error:
        parser.error(str(error))
    torch.set_num_threads(args.threads)
    built = build_screen(
        args.problem, args.recipe, changes, args.reservoirs, args.seed, scale=args.scale
    )
    result = train(*built)
    print(f"{args.problem}, {args.recipe}, {args.reservoirs} draws from seed {args.seed}:")
    print("\n".join(report(result)))
    print(f"{result['seconds']:.0f} s, peak RSS {result['peak_rss_gb']:.2f} GB")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(config=vars(args), **result), f, indent=1)


if __name__ == "__main__":
    main()
