"""How far through a closed loop the hypergradient means something.

    python -m experiments.tune_timeseries --task lorenz --size 1000 --json runs/lorenz.json …
    python -m experiments.tune_horizon runs/lorenz.json --horizons 100 200 400 800

Reads what ``experiments.tune_timeseries --json`` wrote (its task, size and search seeds, and
the best settings of TPE and of the gradient) and, at each of the two settings and at a
neighbour with a spectral radius ``--nudge`` larger (relative), takes the gradient of the
closed-loop stand-in (:func:`torch_esn.tune.forecast_loss`, ``--loss-starts`` loops after
training, scored at every step) for each horizon: the loss, the gradient's norm in the
descent's own coordinates, and the cosine between the gradients at the setting and at its
neighbour. Through a chaotic loop the gradient grows with the horizon, and once the loops
outlast the forecasts' valid time it stops agreeing reliably with its neighbour's. The
backward pass keeps every loop's states: memory grows as loss starts × horizon × N × 2 × the
search seeds (1600 steps at N = 1000 and three seeds: about 14 GB).
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from experiments.tune_timeseries import BOUNDS, forecast_stand_in, read_run
from torch_esn import Reservoir
from torch_esn.tune import Hyperparameters


def gradients(stand_in, reservoir, settings: list[dict]) -> tuple[torch.Tensor, torch.Tensor]:
    """The stand-in's loss (E,) at each setting and its gradient (E, 5) in the stored
    coordinates (the input scale and ridge in their logarithm)."""
    hyper = Hyperparameters.from_settings(settings, bounds=BOUNDS)
    loss = stand_in(reservoir, hyper)
    loss.sum().backward()  # each loss depends on its own setting only
    grad = torch.stack([tensor.grad for _, tensor in hyper.named_tensors()], dim=1)
    return loss.detach(), grad


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", help="a JSON file of experiments.tune_timeseries --json")
    parser.add_argument("--horizons", type=int, nargs="+", default=[100, 200, 400, 800])
    parser.add_argument("--loss-starts", type=int, default=20)
    parser.add_argument("--nudge", type=float, default=0.002, help="the neighbour's radius, ×")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)

    run, objective = read_run(args.run)
    config = run["config"]
    if config["task"] == "narma10":
        raise SystemExit("narma10 has no closed loop: its stand-in is the one-step readout")
    seeds = config["seeds"]
    reservoir = Reservoir(
        objective.input_size,
        config["size"],
        input_bias=1.0,
        density=min(1.0, 10 / config["size"]),
        instances=2 * len(seeds),
        seed=[s for _ in range(2) for s in seeds],  # the setting, then its neighbour
        dtype=torch.float64,
    )
    rows = []
    for name in ("tpe", "gradient"):
        setting = run["test"][name]["setting"]
        neighbour = {**setting, "spectral_radius": setting["spectral_radius"] * (1 + args.nudge)}
        for horizon in args.horizons:
            start = time.perf_counter()
            stand_in = forecast_stand_in(objective, args.loss_starts, horizon)
            loss, grad = gradients(stand_in, reservoir, [setting, neighbour])
            cosine = float(torch.nn.functional.cosine_similarity(grad[0], grad[1], dim=0))
            rows.append(
                dict(
                    setting=name,
                    horizon=horizon,
                    loss=float(loss[0]),
                    norm=float(grad[0].norm()),
                    cosine=cosine,
                )
            )
            print(
                f"{name:>8}, {horizon:>5} steps: loss {float(loss[0]):.3e}, gradient norm "
                f"{float(grad[0].norm()):.2e}, cosine with the neighbour's {cosine:+.2f} "
                f"({time.perf_counter() - start:.0f} s)"
            )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(config=vars(args), run=config, rows=rows), f, indent=2)


if __name__ == "__main__":
    main()
