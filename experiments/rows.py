"""Chapter 6's rows: a recipe's trials trained and scored in a worker process, split into
shards over processes and merged back into exactly the unsplit row."""

from __future__ import annotations

import dataclasses
import itertools
import resource
import time
from concurrent.futures import as_completed
from dataclasses import dataclass, field

import torch
from torch.utils.tensorboard import SummaryWriter

from rl.analysis import greedy_episodes
from rl.metrics import settled_steps_per_goal

from .problems import build
from .progress import ProgressBar
from .recipe import change_label, changed
from .recipes import RECIPES
from .scoring import EPISODE_CAP, Score, train_and_score
from .workers import cores, gather_over_ranks, worker_pool


@dataclass(frozen=True)
class Row:
    """One row of a chapter-6 table: a recipe's trials on a problem.

    Attributes:
        problem, recipe: names in :data:`experiments.recipes.RECIPES`.
        trials, seed: trial b is seeded ``seed + b``.
        env_kwargs: the environment's settings (e.g. Acrobot's ``integrator``).
        scale: the schedule's length as a fraction of the thesis's.
        episodes: after training, run each trial's greedy episode from the start.
        changes: ``(name, value)`` pairs applied to the recipe (``--change``).
        logdir: a TensorBoard directory for the row's scalars (None: none written).
    """

    problem: str
    recipe: str
    trials: int
    seed: int = 0
    env_kwargs: dict = field(default_factory=dict)
    scale: float = 1.0
    episodes: bool = False
    changes: tuple = ()
    logdir: str | None = None

    @property
    def label(self) -> str:
        return change_label(self.recipe, dict(self.changes))


def run_row(row: Row, threads: int | None = None, progress: int | None = None) -> dict:
    """One recipe's whole schedule; the shortest goal episode and every goal episode's length
    (``goal_episodes``, per trial, and what they make of the steps per goal: ``settled``,
    :func:`rl.metrics.settled_steps_per_goal`) are measured over the scored segment only.
    Peak resident memory is this process's (one row per process). With ``row.episodes``,
    each trained trial then runs one greedy episode from the start state (its actions, and
    the states of the three best trials, go into the result). ``threads``: torch's thread
    count (in a worker process); ``progress``: show a progress bar at this line of the
    terminal (:class:`experiments.progress.ProgressBar`)."""
    if threads is not None:
        torch.set_num_threads(threads)
    problem_name, recipe_name = row.problem, row.recipe
    trials, seed, env_kwargs, scale = row.trials, row.seed, row.env_kwargs, row.scale
    changes, episodes = row.changes, row.episodes
    recipe = changed(RECIPES[problem_name][recipe_name], dict(changes), recipe_name)
    writer = None
    if row.logdir is not None:
        writer = SummaryWriter(f"{row.logdir}/{problem_name}/{row.label}_seed{seed}_trials{trials}")
    run = build(
        problem_name, recipe, trials, seed=seed, env_kwargs=env_kwargs, scale=scale, writer=writer
    )
    with ProgressBar(run, f"{row.label} seeds {seed}…{seed + trials - 1}", progress):
        result, records, goal_episodes, seconds = train_and_score(run)
    if writer is not None:
        writer.close()
    shortest = run.trainer.shortest_goal_episode
    greedy = None
    if episodes:
        found = greedy_episodes(run.trainer.critic, run.trainer.env, EPISODE_CAP[problem_name])
        longest = int(found.lengths.max())
        best = result.ept.argsort(descending=True)[:3].tolist()
        greedy = dict(
            actions=found.actions[:longest].tolist(),
            lengths=found.lengths.tolist(),
            best_trials=best,
            best_states=found.states[:longest, best].tolist(),
        )
    selection = run.trainer.selection
    return dict(
        recipe=row.label,
        trials=trials,
        seed=seed,
        episodes=greedy,
        # per trial, the refits kept and rejected (recipes that select readouts)
        selection=None
        if selection is None
        else dict(accepted=selection.accepted.tolist(), rejected=selection.rejected.tolist()),
        goal_episodes=goal_episodes,
        settled=settled_steps_per_goal(goal_episodes),
        ept=result.ept.tolist(),
        records=records.tolist(),
        mean=result.mean,
        best_tenth=result.best_tenth,
        best=result.best,
        best_episode=int(shortest[shortest > 0].min()) if bool((shortest > 0).any()) else None,
        seconds=seconds,
        peak_rss_gb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
    )


def run_rows(rows: list[Row], workers: int, shards: int | None = None, progress: bool = False):
    """Each row in a fresh process (so that its peak memory is its own), ``workers`` at a
    time; results as they finish. Each row's trials are split into ``shards`` (default:
    the workers left over per row) by :func:`shard_row`, run ``workers`` at a time and
    merged (:func:`merge_shards`): trial b seeded s runs exactly as one trial seeded s + b,
    so the merged row equals the unsplit one. More shards than workers bound a row's
    memory: only ``workers`` shards are resident at once. ``progress``: a progress bar per
    shard."""
    threads = max(1, cores() // workers)
    if shards is None:
        shards = max(1, workers // max(1, len(rows)))
    with worker_pool(workers, max_tasks_per_child=1) as pool:
        start = time.perf_counter()
        split = [shard_row(row, shards) for row in rows]
        futures = {}
        for i, parts in enumerate(split):
            for part in parts:
                line = len(futures) if progress else None
                futures[pool.submit(run_row, part, threads, line)] = i
        done: dict[int, list] = {}
        for future in as_completed(futures):
            i = futures[future]
            done.setdefault(i, []).append(future.result())
            if len(done[i]) == len(split[i]):
                yield merge_shards(done.pop(i), workers, time.perf_counter() - start)


def run_row_over_ranks(row: Row, group=None, threads: int | None = None) -> dict:
    """One row split over the ranks of a ``torch.distributed`` process group (launched by
    ``torchrun``, on one machine or several): rank r runs shard r of :func:`shard_row`,
    every rank gathers the shards' results (``all_gather_object``) and returns the merged
    row, which equals the row run whole in one process."""

    def share(rank: int, world: int) -> dict | None:
        parts = shard_row(row, world)
        return run_row(parts[rank], threads) if rank < len(parts) else None

    gathered = gather_over_ranks(share, "run_row_over_ranks", group)
    return merge_shards([r for r in gathered if r is not None])


def shard_row(row: Row, shards: int) -> list[Row]:
    """A row's trials as up to ``shards`` contiguous runs, each with its seed moved to its
    first trial."""
    bounds = [row.trials * k // shards for k in range(shards + 1)]
    return [
        dataclasses.replace(row, trials=hi - lo, seed=row.seed + lo)
        for lo, hi in itertools.pairwise(bounds)
        if hi > lo
    ]


def merge_shards(parts: list[dict], workers: int | None = None, wall: float = 0.0) -> dict:
    """One row's result from its shards' (in any order): trials in seed order, the scores of
    all of them, and what the machine spent. With no more shards than ``workers`` (default:
    all side by side) the time is the slowest shard's and the memory the sum of their peaks
    (what the machine held); with more, the time is ``wall`` (from the start of
    :func:`run_rows` to the row's last shard: with several rows, their shards share the
    workers) and the memory the sum of the ``workers`` largest peaks, a bound on what was
    held at once."""
    concurrent = len(parts) if workers is None else min(workers, len(parts))
    if len(parts) == 1:
        return parts[0]
    parts = sorted(parts, key=lambda r: r["seed"])
    ept = torch.tensor([e for r in parts for e in r["ept"]], dtype=torch.float64)
    result = Score(ept)
    episodes = [r["best_episode"] for r in parts if r["best_episode"] is not None]
    goal_episodes = [lengths for r in parts for lengths in r["goal_episodes"]]
    merged = dict(
        parts[0],
        trials=len(ept),
        ept=ept.tolist(),
        records=torch.cat([torch.tensor(r["records"]) for r in parts], 1).tolist(),
        goal_episodes=goal_episodes,
        settled=settled_steps_per_goal(goal_episodes),
        mean=result.mean,
        best_tenth=result.best_tenth,
        best=result.best,
        best_episode=min(episodes) if episodes else None,
        seconds=max(r["seconds"] for r in parts) if concurrent == len(parts) else wall,
        peak_rss_gb=sum(sorted(r["peak_rss_gb"] for r in parts)[-concurrent:]),
        shards=len(parts),
    )
    if parts[0].get("selection") is not None:
        merged["selection"] = {
            k: [n for r in parts for n in r["selection"][k]] for k in ("accepted", "rejected")
        }
    if parts[0]["episodes"] is not None:
        merged["episodes"] = _merge_episodes(parts)
    return merged


def _merge_episodes(parts: list[dict]) -> dict:
    """The shards' greedy episodes as one: actions padded to the longest (lengths mark the
    valid steps), the three best trials over all shards."""
    longest = max(len(r["episodes"]["actions"]) for r in parts)
    actions, lengths, candidates = [], [], []
    offset = 0
    for r in parts:
        found = r["episodes"]
        a = torch.tensor(found["actions"], dtype=torch.int64).reshape(-1, r["trials"])
        actions.append(torch.cat([a, a.new_zeros(longest - len(a), a.shape[1])]))
        lengths += found["lengths"]
        for k, b in enumerate(found["best_trials"]):
            states = [step[k] for step in found["best_states"]]
            candidates.append((r["ept"][b], offset + b, states))
        offset += r["trials"]
    best = sorted(candidates, key=lambda c: -c[0])[:3]
    steps = max(len(c[2]) for c in best)
    padded = [c[2] + [c[2][-1]] * (steps - len(c[2])) for c in best]
    return dict(
        actions=torch.cat(actions, 1).tolist(),
        lengths=lengths,
        best_trials=[c[1] for c in best],
        best_states=[[p[t] for p in padded] for t in range(steps)],
    )
