"""What a hypergradient step costs against a TPE trial, side by side in one process.

    python benchmarks/tune_cost.py --size 200
    python benchmarks/tune_cost.py --size 1000

The same problem as ``experiments.tune_timeseries`` (Mackey-Glass τ = 17, N units,
reservoir seeds 0–2, 3000 training steps): a TPE trial is one setting of a batch of ten
scored by the search's objective (harvest on the fused kernel, ridge fit, NRMSE84's 50
closed-loop blocks), without a graph; a gradient step is ``forecast_loss`` on four settings
(12 instances) and its backward pass, and within it the harvest's forward and backward
(:func:`torch_esn.tune.harvest`: one autograd node, on the fused kernel for sparse bases);
the rest is features, Gram matrix, solve and 84-step closed loops.
``budget steps`` is how many such steps fit in a third of a 200-trial search's time: the
most a descent may take to meet the tuning target.
"""

from __future__ import annotations

import argparse

import torch
from speed import best_time  # benchmarks/speed.py, beside this script

from experiments.search_timeseries import mackey_glass_series
from experiments.tune_timeseries import BOUNDS, DEFAULT_START, forecast_stand_in
from timeseries.tuning import MackeyGlassNRMSE84
from torch_esn import Reservoir
from torch_esn.tune import Hyperparameters
from torch_esn.tune.losses import TunedUpdate, harvest

SEEDS = (0, 1, 2)
SETTINGS = 4  # the gradient's starts
BATCH = 10  # TPE's batch
TRIALS = 200
REPEATS = 3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=REPEATS, help="the best of this many")
    args = parser.parse_args()
    torch.set_num_threads(1)
    N = args.size
    series = mackey_glass_series()
    objective = MackeyGlassNRMSE84(size=N, seeds=SEEDS, series=series)
    trial = best_time(lambda: objective([dict(DEFAULT_START)] * BATCH), args.repeats) / BATCH

    hyper = Hyperparameters.from_settings([dict(DEFAULT_START)] * SETTINGS, bounds=BOUNDS)
    reservoir = Reservoir(
        1,
        N,
        input_bias=1.0,
        density=min(1.0, 10 / N),
        instances=SETTINGS * len(SEEDS),
        seed=[s for _ in range(SETTINGS) for s in SEEDS],
        dtype=torch.float64,
    )
    loss = forecast_stand_in(objective, 20)
    inputs = series[0, : 5000 - 84].to(torch.float64).expand(reservoir.instances, -1, -1)

    def harvest_forward_backward():
        harvest(TunedUpdate.of(reservoir, hyper), inputs).sum().backward()

    def step_forward():
        with torch.enable_grad():
            loss(reservoir, hyper)

    def step_forward_backward():
        loss(reservoir, hyper).log().sum().backward()

    states = best_time(harvest_forward_backward, args.repeats)
    forward = best_time(step_forward, args.repeats)
    whole = best_time(step_forward_backward, args.repeats)
    budget = TRIALS * trial / 3
    print(
        f"N = {N}: TPE trial {trial:.3f} s (a batch of {BATCH}, {len(SEEDS)} seeds); gradient "
        f"step {whole:.2f} s ({SETTINGS} settings × {len(SEEDS)} seeds: forward {forward:.2f} s, "
        f"of which with the backward the harvest {states:.2f} s) = {whole / trial:.0f} trials; "
        f"a third of {TRIALS} trials is {budget:.1f} s = {budget / whole:.1f} gradient steps"
    )


if __name__ == "__main__":
    main()
