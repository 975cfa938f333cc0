"""Lorenz closed-loop prediction with a K-means mixture of readouts (thesis Fig. 7.2(a)).

    python examples/lorenz_mor.py            # quick: N ∈ {75, 150}, K ∈ {1, 2, 3}, 5 × 10
    python examples/lorenz_mor.py --full     # N = 75 … 500, K = 1 … 5, 30 seeds × 30 runs

For every reservoir size N, ``--seeds`` reservoirs are built as one module (density scaled
so every unit keeps ~10 connections, as ch. 7.2.1 scales ρ), teacher-forced over the
training series, and their readouts fitted — a plain readout for K = 1, a K-means mixture
of readouts gated on the echo state for K > 1. T_closed is then measured as ch. 7.2
prescribes: from the stored end-of-training state, ``--disturbances`` runs each add
U[−0.002, 0.002] to the first closed-loop input and run until the squared error exceeds
0.01. The table prints mean T_closed (± std over reservoirs) and the gain of the best K
over K = 1 beside the thesis's reported gain.

The script also measures the valid prediction time (normalised error f = 0.4, in Lyapunov
times) of one searched N = 1000 reservoir from the end of training, the figure the
literature reports for Lorenz (one draw: ``experiments.search_timeseries`` gives the
distribution over test starts and reservoir seeds).
The data are the Lorenz system (σ = 10, ρ = 28, β = 8/3, RK4, Δt = 0.01), each coordinate
standardised.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch
from torch.utils.tensorboard import SummaryWriter

from timeseries import LORENZ_LYAPUNOV, ClosedLoopPredictor, lorenz, sweep, valid_time
from torch_esn import ESN, EmbellishedState, Reservoir

THESIS_GAIN = {75: "≈ 525 %", 500: "≈ 63 %"}  # ch. 7.2.1; other sizes only in the figure
# The sweep uses a plain ESN and readout features [u, x], as the thesis does. A reservoir
# tuned for Lorenz (slower leak, smaller radius, squared features) predicts ~5x longer at
# K = 1 and leaves MoR nothing to add (`--tuned`); it also gives the valid-time figure.
PLAIN = dict(spectral_radius=0.9, leak_rate=1.0, input_scale=0.5, input_bias=0.2)
TUNED = dict(spectral_radius=0.4, leak_rate=0.5, input_scale=0.2, input_bias=1.0)
# The valid-time reservoir (N = 1000, [u, x, u², x²]), found by
#   python -m experiments.search_timeseries lorenz --trials 100 --batch 10 --squares --evaluate
# (mean valid time 12.9 Lyapunov times over 30 test starts × 10 reservoir seeds it never saw)
SEARCHED = dict(spectral_radius=0.781, leak_rate=0.478, input_scale=0.0849, input_bias=0.788)
SEARCHED_RIDGE = 3.84e-11


def make_reservoir(seed: int, device: str, config: dict):
    def make(n: int, instances: int) -> Reservoir:
        return Reservoir(
            3,
            n,
            density=min(1.0, 10 / n),
            instances=instances,
            seed=seed,
            dtype=torch.float64,
            device=device,
            **config,
        )

    return make


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="the thesis's grid and counts")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--logdir", default="runs/lorenz_mor")
    parser.add_argument("--json", default=None, help="write every figure with its config")
    parser.add_argument("--plots", default=None, help="write the figures to this folder")
    parser.add_argument(
        "--tuned",
        action="store_true",
        help="sweep the tuned reservoir with squared features instead",
    )
    args = parser.parse_args()
    config = TUNED if args.tuned else PLAIN
    sizes = [75, 100, 200, 300, 400, 500] if args.full else [75, 150]
    components = [1, 2, 3, 4, 5] if args.full else [1, 2, 3]
    seeds, disturbances = (30, 30) if args.full else (5, 10)
    train_steps, test_steps = 5000, 3000

    start = time.perf_counter()
    data = lorenz(train_steps + test_steps, seed=args.seed)
    data = (data - data.mean(1, keepdim=True)) / data.std(1, keepdim=True)
    train, test = data[:, :train_steps], data[:, train_steps:]
    cells = sweep(
        train,
        test,
        sizes,
        components,
        make_reservoir(args.seed, args.device, config),
        seeds=seeds,
        disturbances=disturbances,
        washout=200,
        ridge=1e-8,
        seed=args.seed,
        features=EmbellishedState(squares=args.tuned),
    )
    sweep_seconds = time.perf_counter() - start

    writer = SummaryWriter(args.logdir)
    by = {(c.size, c.components): c for c in cells}
    print(
        f"T_closed (steps, squared error ≤ 0.01) — {seeds} reservoirs × {disturbances} "
        f"disturbed runs each, {'tuned' if args.tuned else 'plain'} ESN"
    )
    print(
        f"{'N':>5} "
        + " ".join(f"{'K=' + str(k):>15}" for k in components)
        + f" {'best gain':>10} {'thesis':>9}"
    )
    rows = []
    for n in sizes:
        base = by[n, 1].mean
        gains = {k: 100 * (by[n, k].mean / base - 1) for k in components}
        best = max(components[1:], key=lambda k: gains[k]) if len(components) > 1 else 1
        cells_text = " ".join(f"{by[n, k].mean:>8.1f} ± {by[n, k].std:<5.1f}" for k in components)
        print(f"{n:>5} {cells_text} {gains[best]:>+9.0f}% {THESIS_GAIN.get(n, '—'):>9}")
        for k in components:
            writer.add_scalar(f"lorenz/T_closed/N{n}", by[n, k].mean, k)
        rows.append(
            dict(
                N=n,
                T_closed={k: by[n, k].mean for k in components},
                std_over_reservoirs={k: by[n, k].std for k in components},
                per_reservoir={k: by[n, k].result.mean.tolist() for k in components},
                best_K=best,
                best_gain_percent=gains[best],
                thesis_gain=THESIS_GAIN.get(n),
            )
        )
    print(f"sweep: {sweep_seconds:.1f} s")

    # Valid prediction time of one large reservoir, the figure the literature reports.
    start = time.perf_counter()
    big = Reservoir(
        3, 1000, density=0.01, seed=args.seed, dtype=torch.float64, device=args.device, **SEARCHED
    )
    predictor = ClosedLoopPredictor(
        ESN(big, 3, ridge=SEARCHED_RIDGE, features=EmbellishedState(squares=True)), washout=200
    ).fit(train)
    prediction, _ = predictor.rollout(test_steps - 1)
    lyapunov_times = float(
        valid_time(prediction, test[:, 1:], dt=0.01, lyapunov_exponent=LORENZ_LYAPUNOV)[0]
    )
    print(
        f"valid time, N = 1000, f = 0.4: {lyapunov_times:.2f} Lyapunov times "
        f"({time.perf_counter() - start:.1f} s)"
    )
    writer.add_scalar("lorenz/valid_lyapunov_times_N1000", lyapunov_times, 0)
    if args.plots:
        from timeseries.plots import closed_loop_attractor, t_closed_against_components

        figures = {
            "lorenz-t-closed": t_closed_against_components(cells),
            "lorenz-closed-loop": closed_loop_attractor(
                prediction[0],
                test[0, 1:],
                dt=0.01,
                lyapunov_exponent=LORENZ_LYAPUNOV,
                valid=lyapunov_times,
            ),
        }
        Path(args.plots).mkdir(parents=True, exist_ok=True)
        for name, figure in figures.items():
            figure.savefig(Path(args.plots) / f"{name}.png", dpi=120)
            writer.add_figure(f"lorenz/{name}", figure)  # closes the figure
        print(f"figures: {', '.join(f'{args.plots}/{n}.png' for n in figures)}")
    writer.close()

    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                dict(
                    config=dict(
                        vars(args),
                        sizes=sizes,
                        components=components,
                        seeds=seeds,
                        disturbances=disturbances,
                        reservoir=config,
                        valid_time_reservoir=dict(SEARCHED, ridge=SEARCHED_RIDGE),
                        ridge=1e-8,
                        threshold=0.01,
                        epsilon=0.002,
                    ),
                    table=rows,
                    sweep_seconds=sweep_seconds,
                    valid_lyapunov_times_N1000=lyapunov_times,
                ),
                f,
                indent=2,
            )


if __name__ == "__main__":
    main()
