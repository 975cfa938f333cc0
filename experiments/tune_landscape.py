"""The search objective around two settings: is a search's best a point a descent can reach?

    python -m experiments.tune_timeseries --size 1000 --json runs/mg1000.json …
    python -m experiments.tune_landscape runs/mg1000.json --points 30 --radius 0.01

Reads what ``experiments.tune_timeseries --json`` wrote (its task, size and search seeds,
and the best settings of TPE and of the gradient) and scores, on those seeds, each of the two
settings and ``--points`` uniform draws from the box of half-width ``--radius`` (a fraction
of the search box, in the descent's own scale: logarithmic for the input scale and the
ridge) around it, clipped to the search box. A smooth objective gives neighbours close to the
setting's own score; a rough one scatters them. The fraction of neighbours at or below TPE's
best is how often a step of that size from the setting lands as low as TPE's best.
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from experiments.tune_timeseries import BOUNDS, read_run
from torch_esn.tune import Hyperparameters


def neighbours(setting: dict, points: int, radius: float, seed: int) -> list[dict]:
    """``setting``, then ``points`` settings drawn uniformly from the box of half-width
    ``radius`` × each hyperparameter's box width around it (log scale for the input scale
    and the ridge), projected into :data:`experiments.tune_timeseries.BOUNDS`."""
    if radius < 0:
        raise ValueError(f"radius must be ≥ 0, got {radius}")
    if points < 1:
        raise ValueError(f"points must be ≥ 1, got {points}")
    hyper = Hyperparameters.from_settings([setting] * (points + 1), bounds=BOUNDS)
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for tensor, width in hyper.widths():
            offset = torch.rand(points, generator=generator, dtype=tensor.dtype) * 2 - 1
            tensor[1:] += radius * width * offset
    hyper.project()
    return hyper.settings()


def summary(values: torch.Tensor, threshold: float) -> dict:
    """The setting's own score and its neighbours' spread, for a table row."""
    around = values[1:]
    return dict(
        at=float(values[0]),
        median=float(around.quantile(0.5)),
        best=float(around.min()),
        worst=float(around.max()),
        at_or_below_tpe=float((around <= threshold).double().mean()),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", help="a JSON file of experiments.tune_timeseries --json")
    parser.add_argument("--points", type=int, default=30)
    parser.add_argument("--radius", type=float, default=0.01, help="fraction of the box")
    parser.add_argument("--seed", type=int, default=0, help="of the neighbours' draw")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)

    run, objective = read_run(args.run)
    config = run["config"]
    tpe_best = run["tpe"]["best"]
    print(
        f"{config['task']}, N = {config['size']}, seeds {config['seeds']}: TPE's best "
        f"{tpe_best:.3f}; {args.points} neighbours within ±{args.radius} of the box"
    )
    rows = {}
    for name in ("tpe", "gradient"):
        settings = neighbours(run["test"][name]["setting"], args.points, args.radius, args.seed)
        start = time.perf_counter()
        with torch.no_grad():
            values = torch.tensor(objective(settings), dtype=torch.float64)
        rows[name] = row = summary(values, tpe_best)
        print(
            f"{name:>8}: at it {row['at']:.3f}; neighbours median {row['median']:.3f}, best "
            f"{row['best']:.3f}, worst {row['worst']:.3f}; at or below TPE's best "
            f"{row['at_or_below_tpe']:.0%} ({time.perf_counter() - start:.0f} s)"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(config=vars(args), run=config, rows=rows), f, indent=2)


if __name__ == "__main__":
    main()
