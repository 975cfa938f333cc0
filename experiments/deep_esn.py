"""A deep reservoir against a single reservoir of the same total units: Jaeger's
short-term memory capacity and NARMA-10, over unseen reservoir seeds.

    python -m experiments.deep_esn --seed 200 --reservoirs 10

Both models use the same settings, untuned for either (below): two layers of N/2 units
(the upper driven by the lower's states) against one reservoir of N. Each runs as one batch
of E independent reservoirs (``instances=E``). Memory capacity: u ~ U[−0.8, 0.8], linear
readouts of the states for delays 1…100 (`torch_esn.metrics.memory_capacity`). NARMA-10
(`timeseries.tasks.narma`, the first E of 3E input draws whose series stay bounded): a ridge
readout of [u, x] fitted on 3000 steps after a washout
of 200 and scored by NRMSE on the next 2000.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from timeseries.tasks import narma
from torch_esn import DeepReservoir, EmbellishedState, Readout, Reservoir
from torch_esn.metrics import memory_capacity, nrmse

# ---------------------------------------------------------------- hyperparameters
UNITS = 200  # in all: one reservoir of 200, or two layers of 100
LAYER = dict(spectral_radius=0.9, leak_rate=1.0, density=0.1, input_bias=0.2)
INPUT_SCALE, UPPER_INPUT_SCALE = 0.5, 0.5
MC_STEPS, MC_DELAYS, WASHOUT = 4000, 100, 200
NARMA_TRAIN, NARMA_TEST, RIDGE = 3000, 2000, 1e-8


def models(E: int, seed: int):
    """``{name: reservoir}`` of E instances each, reservoir instance e seeded seed + e."""
    common = dict(instances=E, dtype=torch.float64, **LAYER)
    single = Reservoir(1, UNITS, input_scale=INPUT_SCALE, seed=seed, **common)
    half = UNITS // 2
    deep = DeepReservoir(
        [
            Reservoir(1, half, input_scale=INPUT_SCALE, seed=seed, **common),
            Reservoir(half, half, input_scale=UPPER_INPUT_SCALE, seed=seed + 10_000, **common),
        ]
    )
    return {"single": single, "deep": deep}


@torch.no_grad()
def scores(reservoir, E: int, seed: int) -> dict:
    g = torch.Generator().manual_seed(seed)
    u = (torch.rand(E, MC_STEPS, 1, generator=g, dtype=torch.float64) * 1.6) - 0.8
    x, _ = reservoir(u)
    mc = memory_capacity(x, u, MC_DELAYS, washout=WASHOUT, ridge=RIDGE)
    # NARMA-10 diverges for a few input draws: draw spares and keep the first E bounded
    with np.errstate(over="ignore", invalid="ignore"):
        u, y = narma(WASHOUT + NARMA_TRAIN + NARMA_TEST, batch=3 * E, seed=seed)
    bounded = (y.abs() < 10).all(-1).all(-1).nonzero()[:E, 0]
    if len(bounded) < E:
        raise RuntimeError(f"only {len(bounded)} of {3 * E} NARMA-10 series stayed bounded")
    u, y = u[bounded], y[bounded]
    x, _ = reservoir(u)
    z = EmbellishedState()(u, x)
    fit = slice(WASHOUT, WASHOUT + NARMA_TRAIN)
    test = slice(WASHOUT + NARMA_TRAIN, None)
    readout = Readout(z.shape[-1], 1, instances=E, ridge=RIDGE, dtype=torch.float64)
    readout.fit(z[:, fit], y[:, fit])
    error = nrmse(readout(z[:, test]), y[:, test])
    return dict(memory_capacity=mc, narma10=error.reshape(E, -1).mean(-1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reservoirs", type=int, default=10)
    parser.add_argument("--seed", type=int, default=200)
    args = parser.parse_args()
    torch.set_num_threads(1)
    results = {
        name: scores(r, args.reservoirs, args.seed)
        for name, r in models(args.reservoirs, args.seed).items()
    }
    for metric in ("memory_capacity", "narma10"):
        single, deep = results["single"][metric], results["deep"][metric]
        wins = (
            int((deep > single).sum())
            if metric == "memory_capacity"
            else int((deep < single).sum())
        )
        print(
            f"{metric}: single {single.mean():.3f} ± {single.std():.3f}, deep "
            f"{deep.mean():.3f} ± {deep.std():.3f}; deep better in {wins} of "
            f"{args.reservoirs} seeds (paired mean difference {(deep - single).mean():+.3f})"
        )


if __name__ == "__main__":
    main()
