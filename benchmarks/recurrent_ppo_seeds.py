"""The RecurrentPPO benchmark's seeds read out: one line a seed, their spread, the seeds of
runs made apart read back together (``--summarise``), and ESN_lr's trials tested against
them (``--against``). Loaded by ``benchmarks/recurrent_ppo.py``."""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from rl.metrics import compare


def report(r: dict) -> None:
    """One seed's line, with its other scores where it has them."""
    if "steps_per_fall" in r:
        print(
            f"seed {r['seed']}: {r['steps_per_fall']:.1f} steps per fall ({r['falls']} falls in "
            f"{r['eval_steps']} steps), {r['train_seconds']:.0f} s of training",
            flush=True,
        )
        return
    print(
        f"seed {r['seed']}: {r['steps_per_goal']:.1f} steps per goal "
        f"({r['goals_per_1000_steps']:.2f} goals/1000 steps), shortest episode "
        f"{r['shortest_episode']}, {r['train_seconds']:.0f} s of training",
        flush=True,
    )
    for key, name in (("long_eval", "deterministic"), ("stochastic_eval", "sampled actions")):
        if key in r:
            print(
                f"  {name}, over {r[key]['steps']} evaluation steps: "
                f"{r[key]['goals_per_1000_steps']:.2f} goals/1000 steps",
                flush=True,
            )
    if "training_by_goal" in r:
        stages = ", ".join(
            f"{goal}: {1000 * stage['goals'] / stage['steps']:.2f}"
            for goal, stage in r["training_by_goal"].items()
        )
        print(f"  training goals/1000 steps at each goal: {stages}", flush=True)


def against_esn(results: list[dict], harness_json: str) -> None:
    """ESN_lr's trials (a ``python -m experiments.chapter6 … --json`` file, its first row)
    against the RecurrentPPO seeds, in goals per 1000 steps: the difference of the means
    with Welch's 95 % interval and p, and the Mann–Whitney U test's p; for each of the
    seeds' scores, and for each seed's better of its deterministic and sampled scores (a
    choice made after the fact, in RecurrentPPO's favour) — :func:`rl.metrics.compare`."""
    with open(harness_json) as f:
        row = json.load(f)["results"][0]
    esn = np.asarray(row["ept"], dtype=float)
    scores = {"protocol": [r["goals_per_1000_steps"] for r in results]}
    for key, name in (("long_eval", "long evaluation"), ("stochastic_eval", "sampled actions")):
        if all(key in r for r in results):
            scores[name] = [r[key]["goals_per_1000_steps"] for r in results]
    if "long evaluation" in scores and "sampled actions" in scores:  # the most in PPO's favour
        scores["better of the two, per seed"] = np.maximum(
            scores["long evaluation"], scores["sampled actions"]
        )
    for name, ppo in scores.items():
        ppo = np.asarray(ppo, dtype=float)
        if len(ppo) < 2:
            print(f"{name}: one seed gives no spread to test against")
            continue
        c = compare(torch.from_numpy(esn), torch.from_numpy(ppo))
        print(
            f"{name}: {row['recipe']} {esn.mean():.2f} ± {esn.std(ddof=1):.2f} ({len(esn)} "
            f"trials) − RecurrentPPO {ppo.mean():.2f} ± {ppo.std(ddof=1):.2f} ({len(ppo)} "
            f"seeds) = {c['difference']:+.2f} [{c['low']:+.2f}, {c['high']:+.2f}] goals/1000 "
            f"steps, Welch p = {c['welch_p']:.2g}, Mann–Whitney p = {c['mann_whitney_p']:.2g}"
        )


def totals(results: list[dict]) -> None:
    """The seeds' spread in one line."""
    if "steps_per_fall" in results[0]:
        per_fall = np.array([r["steps_per_fall"] for r in results])
        print(f"steps per fall: median {np.median(per_fall):.1f}, mean {per_fall.mean():.1f}")
    else:
        ept = np.array([r["goals_per_1000_steps"] for r in results])
        spread = ept.std(ddof=1) if len(ept) > 1 else 0
        print(f"mean {ept.mean():.2f} ± {spread:.2f} goals/1000 steps")


def summarise(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``--summarise``: the seeds of earlier runs, read back, reported and tested."""
    results, seen = [], set()
    for path in args.summarise:
        with open(path) as f:
            run = json.load(f)
        if run["config"]["problem"] != args.problem:
            parser.error(
                f"--summarise: {path} holds {run['config']['problem']!r} seeds, not "
                f"{args.problem!r}"
            )
        for r in run["results"]:
            if r["seed"] in seen:
                parser.error(f"--summarise: seed {r['seed']} appears twice (again in {path})")
            seen.add(r["seed"])
            results.append(r)
    results.sort(key=lambda r: r["seed"])
    print(f"RecurrentPPO on {args.problem}: {len(results)} seeds from {len(args.summarise)} files")
    for r in results:
        report(r)
    totals(results)
    if args.against:
        against_esn(results, args.against)
