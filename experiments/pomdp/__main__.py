"""A POMDP benchmark of reservoir memory against today's memory models: tasks ×
contenders × seeds, one resumable JSON per cell, reported with rliable.

    pip install -e ".[gym,peers,pomdp,plot]"
    python -m experiments.pomdp --quick                      # 2 tasks, 2 seeds, ≤ 10 min
    python -m experiments.pomdp --seeds 0 1 2 3 4 --workers 2
    python -m experiments.pomdp --shard 0/2 …  and  --shard 1/2 …   (two machines, one --out)
    python -m experiments.pomdp --seeds 0 1 2 3 4 --report-only --figures docs/figures

Cells already in ``--out`` are read back, not rerun: an interrupted run resumes. Scores are
the mean return of 10 deterministic episodes after training; normalised by the random and
best-known returns of :mod:`experiments.pomdp.tasks`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from .cells import cells, read, run_cells, shard
from .contenders import CONTENDERS
from .report import pivot, profiles, sample_efficiency, score_matrices, tables
from .tasks import TASKS, random_return

QUICK_TASKS = ("cartpole-novel", "repeat-previous-easy")


def normalisation(folder: Path, tasks) -> dict:
    """task → (random return, best-known return), the random ones measured once and kept
    in ``folder/normalisation.json``."""
    path = folder / "normalisation.json"
    known = json.loads(path.read_text()) if path.exists() else {}
    for name in tasks:
        if name not in known:
            known[name] = [random_return(TASKS[name]), TASKS[name].best]
    folder.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(known, indent=1))
    return {name: tuple(known[name]) for name in tasks}


def figures(results, norm, tasks, folder: Path, label: str) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.6))
    matrices = score_matrices(results, norm, list(tasks))
    taus = np.linspace(-0.25, 1.25, 61)
    colour = {c: f"C{i}" for i, c in enumerate(CONTENDERS)}  # one per contender, both panels
    for contender, (t, points, band) in profiles(matrices, taus).items():
        left.plot(t, points, label=contender, color=colour[contender])
        left.fill_between(t, band[0], band[1], alpha=0.2, color=colour[contender])
    left.set(xlabel="normalised score τ", ylabel="fraction of runs > τ", title="profiles")
    for contender, (fractions, iqm) in sample_efficiency(results, norm).items():
        right.plot(fractions, iqm, marker="o", label=contender, color=colour[contender])
    right.set(xlabel="fraction of the steps", ylabel="IQM normalised score", title="samples")
    right.legend(fontsize=7)
    fig.tight_layout()
    path = folder / f"pomdp-{label}.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return [path]


def tensorboard(results, norm, logdir: str) -> None:
    from torch.utils.tensorboard import SummaryWriter

    for contender, (fractions, iqm) in sample_efficiency(results, norm).items():
        with SummaryWriter(f"{logdir}/{contender}") as writer:
            for fraction, value in zip(fractions, iqm, strict=True):
                writer.add_scalar("pomdp/iqm_normalised", value, round(fraction * 1000))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", choices=list(TASKS), default=list(TASKS))
    parser.add_argument("--contenders", nargs="+", choices=CONTENDERS, default=list(CONTENDERS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--fraction", type=float, default=1.0, help="of each task's steps")
    parser.add_argument("--quick", action="store_true", help="2 tasks, 2 seeds, a tenth")
    parser.add_argument("--out", default="runs/pomdp", help="the cells' folder")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--shard", default="0/1", help="index/count: this machine's cells")
    parser.add_argument("--report", action="store_true", help="print the tables")
    parser.add_argument(
        "--report-only", action="store_true", help="run nothing: report the cells in --out"
    )
    parser.add_argument("--figures", default=None, help="write the report's figures here")
    parser.add_argument("--tensorboard", default=None, help="write the curves here")
    args = parser.parse_args()
    if args.quick:
        args.tasks, args.seeds, args.fraction = list(QUICK_TASKS), [0, 1], 0.1
        args.out = args.out if args.out != "runs/pomdp" else "runs/pomdp-quick"
        args.report = True
    index, count = (int(x) for x in args.shard.split("/"))
    folder = Path(args.out)
    norm = normalisation(folder, args.tasks)
    todo = cells(args.tasks, args.contenders, args.seeds, fraction=args.fraction)
    if args.report_only:
        args.report = True
    else:
        run_cells(shard(todo, index, count), folder, args.workers)
    # the report reads back every cell there is (other shards' too)
    results = [r for r in (read(c, folder) for c in todo) if r is not None]
    if args.report:
        print(pivot(results, norm, args.tasks) + "\n")
        print(tables(results, norm, args.tasks))
        for task in args.tasks:
            if TASKS[task].published:
                print(f"{task}: {TASKS[task].published}")
    if args.figures:
        label = "quick" if args.quick else "suite"
        for path in figures(results, norm, args.tasks, Path(args.figures), label):
            print(f"figure: {path}")
    if args.tensorboard:
        tensorboard(results, norm, args.tensorboard)


if __name__ == "__main__":
    main()
