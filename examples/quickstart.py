"""Quick start: fit ESNs and let them run closed loop on a quasi-periodic signal.

    python examples/quickstart.py [--seeds 5] [--json PATH]

For each reservoir size N, ``--seeds`` independent reservoirs are built as one module
(``instances=E``), teacher-forced over 3000 steps, fitted in closed form, and then run
autonomously, each prediction fed back as the next input. The table reports the one-step
(open-loop) training NRMSE and the closed-loop valid steps: how long the squared error
stays below 0.01.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import torch

from torch_esn import ESN, Reservoir, metrics


def signal(steps: int) -> torch.Tensor:
    t = torch.arange(steps, dtype=torch.float64)
    return (0.5 * torch.sin(0.2 * t) + 0.25 * torch.sin(0.2 * math.sqrt(2) * t)).view(1, -1, 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--train", type=int, default=3000)
    parser.add_argument("--horizon", type=int, default=2000)
    parser.add_argument("--json", type=str, default=None)
    args = parser.parse_args()

    series = signal(args.train + args.horizon + 1)
    u, y = series[:, : args.train], series[:, 1 : args.train + 1]
    future = series[:, args.train + 1 :]
    E, washout = args.seeds, 200
    rows = []
    print(f"{'N':>5} {'train NRMSE':>12} {'closed-loop valid steps':>26} {'time (s)':>9}")
    for n in (25, 50, 100, 200, 400):
        start = time.perf_counter()
        reservoir = Reservoir(
            1,
            n,
            spectral_radius=0.9,
            leak_rate=0.5,
            input_scale=0.5,
            input_bias=0.2,
            instances=E,
            seed=args.seed,
            dtype=torch.float64,
        )
        esn = ESN(reservoir, 1, ridge=1e-8)
        batch = lambda t: t.expand(E, -1, -1)  # noqa: E731 - the same series for every seed
        esn.fit(batch(u), batch(y), washout=washout)
        with torch.no_grad():
            fitted, h = esn(batch(u))
            u0 = series[:, args.train].expand(E, -1)
            generated, _ = esn.generate(args.horizon, u0, h)
        train = metrics.nrmse(fitted[:, washout:], batch(y)[:, washout:])
        valid = metrics.valid_steps(generated, batch(future), 0.01).double()
        seconds = time.perf_counter() - start
        rows.append(
            dict(
                N=n,
                seeds=E,
                train_nrmse=train.tolist(),
                valid_steps=valid.tolist(),
                seconds=seconds,
            )
        )
        print(
            f"{n:>5} {train.mean():>12.2e} {valid.mean():>14.0f} ± {valid.std():<9.0f} "
            f"{seconds:>9.2f}"
        )
    print(f"(valid steps capped at the horizon, {args.horizon}; mean ± std over {E} seeds)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(config=vars(args), results=rows), f, indent=2)


if __name__ == "__main__":
    main()
