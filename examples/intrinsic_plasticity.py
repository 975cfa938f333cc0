"""Intrinsic plasticity as a pre-training step: NARMA-10 before and after adapting the units.

    python examples/intrinsic_plasticity.py [--reservoirs 10] [--std 0.2] [--seed 0]

E reservoirs, over-driven by a large input scale, are built as one module
(``instances=E``). Each is fitted in closed form on
NARMA-10 and scored on a fresh stretch of it; then every unit's gain and bias are adapted
towards a Gaussian output of mean 0 and standard deviation ``--std`` on the training input
(Schrauwen et al. 2008, :func:`torch_esn.plasticity.intrinsic_plasticity`), folded into the
reservoir's weights, and the readout is fitted and scored again. The table shows the units'
output spread and the test NRMSE, before and after, for each reservoir. At a well-chosen
input scale (1.0 here) the adaptation has little to mend and the NRMSE gets worse: tune the
scales first, then adapt.
"""

from __future__ import annotations

import argparse

import torch

from timeseries.tasks import narma
from torch_esn import Readout, Reservoir, metrics
from torch_esn.plasticity import intrinsic_plasticity

HIDDEN_SIZE = 200
SPECTRAL_RADIUS = 0.9
LEAK_RATE = 1.0
INPUT_SCALE = 3.0  # over-driven: many units saturate before adaptation
INPUT_BIAS = 0.5
RIDGE = 1e-8
TRAIN, TEST, WASHOUT = 4000, 2000, 200
LEARNING_RATE = 5e-4
EPOCHS = 2


def test_nrmse(reservoir: Reservoir, u, y) -> torch.Tensor:
    """Fit each instance's readout on the training stretch, score it on the test stretch."""
    E = reservoir.instances
    with torch.no_grad():
        x, _ = reservoir(u.expand(E, -1, -1))
    train, test = slice(WASHOUT, TRAIN), slice(TRAIN, TRAIN + TEST)
    readout = Readout(reservoir.hidden_size, 1, instances=E, dtype=torch.float64)
    readout.fit(x[:, train], y.expand(E, -1, -1)[:, train], ridge=RIDGE)
    with torch.no_grad():
        return metrics.nrmse(readout(x[:, test]), y.expand(E, -1, -1)[:, test])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reservoirs", type=int, default=10)
    parser.add_argument("--std", type=float, default=0.2)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)

    u, y = narma(TRAIN + TEST, 10, seed=args.seed)
    reservoir = Reservoir(
        1,
        HIDDEN_SIZE,
        spectral_radius=SPECTRAL_RADIUS,
        leak_rate=LEAK_RATE,
        input_scale=INPUT_SCALE,
        input_bias=INPUT_BIAS,
        instances=args.reservoirs,
        seed=args.seed,
        dtype=torch.float64,
    )
    E = reservoir.instances
    with torch.no_grad():
        spread_before = reservoir(u.expand(E, -1, -1))[0][:, WASHOUT:].std(1).mean(-1)
    before = test_nrmse(reservoir, u, y)

    result = intrinsic_plasticity(
        reservoir,
        u[:, :TRAIN].expand(E, -1, -1),
        std=args.std,
        learning_rate=LEARNING_RATE,
        epochs=EPOCHS,
    )
    with torch.no_grad():
        spread_after = reservoir(u.expand(E, -1, -1))[0][:, WASHOUT:].std(1).mean(-1)
    after = test_nrmse(reservoir, u, y)

    print(f"NARMA-10, N = {HIDDEN_SIZE}, IP towards N(0, {args.std}²), {EPOCHS} epochs")
    print(f"{'seed':>5} {'unit std before':>16} {'after':>7} {'NRMSE before':>13} {'after':>7}")
    for e in range(E):
        print(
            f"{args.seed + e:>5} {spread_before[e]:>16.3f} {spread_after[e]:>7.3f} "
            f"{before[e]:>13.4f} {after[e]:>7.4f}"
        )
    print(
        f"median NRMSE {before.median():.4f} → {after.median():.4f}; "
        f"mean gain {result.gain.mean():.3f}, mean bias {result.bias.mean():+.3f}"
    )


if __name__ == "__main__":
    main()
