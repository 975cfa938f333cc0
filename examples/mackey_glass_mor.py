"""Mackey-Glass (τ = 17) with ESNs and mixtures of readouts (thesis Fig. 7.3(a), 7.4).

    python examples/mackey_glass_mor.py          # quick: about a minute
    python examples/mackey_glass_mor.py --full   # the thesis's counts, N = 1000 for NRMSE84

Three experiments on one series (RK4, Δt = 0.1, sampled every 1.0 time unit, transformed
to tanh(x − 1) as Jaeger does):

1. Fig. 7.3(a): closed-loop T_closed (squared error ≤ 0.01, ε = 0.002 disturbances) over
   reservoir sizes N and K-means components K, the gate fed a delay embedding of the input
   series (dimension 13, ch. 7.2.2).
2. Fig. 7.4: open-loop training and test MSE of the mixture against K for one reservoir:
   training error falls with K, test error falls and then rises as the readouts overfit.
3. Jaeger & Haas (2004)'s NRMSE84: 3000 training steps, then 50 blocks of 1000
   teacher-forced and 84 free steps (blocks start 200 steps apart).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch
from torch.utils.tensorboard import SummaryWriter

from timeseries import mackey_glass, nrmse84, sweep
from torch_esn import ESN, KMeansGate, MixtureOfReadouts, Reservoir, delay_embed, metrics

EMBEDDING = 13
CONFIG = dict(spectral_radius=0.8, leak_rate=1.0, input_scale=1.0, input_bias=0.2)
# For NRMSE84: the best of 200 settings searched at N = 1000, each scored on reservoir seeds
# 0, 1 and 2 (a setting must hold on three reservoirs, not one), by
#   python -m experiments.search_timeseries mackey-glass --trials 200 --batch 10 \
#       --seeds 0 1 2 --evaluate
# (at the unseen seeds 100…109: mean 4.8e-5, median 4.5e-5, worst 7.2e-5; on another
# stretch of the attractor mean 3.5e-5, worst 6.0e-5).
NRMSE_CONFIG = dict(spectral_radius=1.067, leak_rate=0.731, input_scale=1.059, input_bias=0.272)
NRMSE_RIDGE = 5.45e-11


def reservoir(n: int, instances: int, seed: int, device: str, config: dict = CONFIG):
    return Reservoir(
        1,
        n,
        density=min(1.0, 10 / n),
        instances=instances,
        seed=seed,
        dtype=torch.float64,
        device=device,
        **config,
    )


@torch.no_grad()
def open_loop_against_k(series, n, components, seed, device, train_steps, test_steps):
    """Fig. 7.4: open-loop (one-step) MSE of a K-means MoR on the delay embedding."""
    res = reservoir(n, 1, seed, device)
    u, y = series[:, :-1], series[:, 1:]
    states, _ = res(u.to(res.dtype))
    z = torch.cat([u, states], -1)
    v = delay_embed(u, EMBEDDING)
    split, washout = train_steps, 100
    rows = []
    for k in components:
        gate = KMeansGate(k, EMBEDDING, seed=seed, n_init=3, dtype=torch.float64, device=device)
        mor = MixtureOfReadouts(
            gate, z.shape[-1], 1, ridge=1e-9, dtype=torch.float64, device=device
        )
        mor.fit(z[:, washout:split], y[:, washout:split], v=v[:, washout:split])
        train = metrics.mse(mor(z[:, washout:split], v=v[:, washout:split]), y[:, washout:split])
        end = split + test_steps
        test = metrics.mse(mor(z[:, split:end], v=v[:, split:end]), y[:, split:end])
        rows.append(dict(K=k, train_mse=float(train), test_mse=float(test)))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--logdir", default="runs/mackey_glass_mor")
    parser.add_argument("--json", default=None)
    parser.add_argument(
        "--plots",
        default=None,
        help="write the T_closed (Fig. 7.3(a)) and open-loop (Fig. 7.4) figures here",
    )
    args = parser.parse_args()
    full = args.full
    sizes = [50, 100, 200, 400] if full else [50, 100]
    components = [1, 2, 3, 4, 5] if full else [1, 2, 3]
    seeds, disturbances = (30, 30) if full else (5, 10)
    nrmse_size, blocks = (1000, 50) if full else (1000, 20)
    writer = SummaryWriter(args.logdir)
    out = dict(
        config=dict(
            vars(args),
            sizes=sizes,
            components=components,
            seeds=seeds,
            disturbances=disturbances,
            reservoir=CONFIG,
            embedding=EMBEDDING,
        )
    )

    start = time.perf_counter()
    train_steps, horizon = 3000, 2000
    length = train_steps + 1 + max(horizon, (blocks - 1) * 200 + 1084)
    series = torch.tanh(mackey_glass(length, subsample=10, transient=500) - 1.0)
    print(f"series: {length} samples in {time.perf_counter() - start:.1f} s")

    # 1. Fig. 7.3(a)
    start = time.perf_counter()
    train, test = (
        series[:, : train_steps + 1],
        series[:, train_steps + 1 : train_steps + 1 + horizon],
    )
    cells = sweep(
        train,
        test,
        sizes,
        components,
        lambda n, e: reservoir(n, e, args.seed, args.device),
        seeds=seeds,
        disturbances=disturbances,
        washout=100,
        ridge=1e-9,
        gate_embedding=EMBEDDING,
        seed=args.seed,
    )
    by = {(c.size, c.components): c for c in cells}
    print(
        f"\nFig. 7.3(a): T_closed (steps; capped at {horizon}), K-means gate on a "
        f"{EMBEDDING}-dim delay embedding, {seeds} reservoirs × {disturbances} runs"
    )
    print(f"{'N':>5} " + " ".join(f"{'K=' + str(k):>17}" for k in components))
    table = []
    for n in sizes:
        print(
            f"{n:>5} "
            + " ".join(f"{by[n, k].mean:>9.1f} ± {by[n, k].std:<5.1f}" for k in components)
        )
        for k in components:
            writer.add_scalar(f"mackey_glass/T_closed/N{n}", by[n, k].mean, k)
        table.append(
            dict(
                N=n,
                T_closed={k: by[n, k].mean for k in components},
                std_over_reservoirs={k: by[n, k].std for k in components},
                capped_runs={k: by[n, k].result.capped for k in components},
            )
        )
    print(
        "thesis: the smallest reservoir gains most, the largest not at all, and K = 2 "
        "drops for every N"
    )
    out["fig_7_3a"] = dict(table=table, seconds=time.perf_counter() - start)
    if args.plots:
        from timeseries.plots import t_closed_against_components

        figure = t_closed_against_components(cells)
        Path(args.plots).mkdir(parents=True, exist_ok=True)
        figure.savefig(Path(args.plots) / "mackey-glass-t-closed.png", dpi=120)
        writer.add_figure("mackey_glass/t_closed", figure)  # closes the figure

    # 2. Fig. 7.4
    start = time.perf_counter()
    ks = [1, 2, 3, 4, 6, 8, 12, 16, 24] if full else [1, 2, 4, 8, 16]
    rows = open_loop_against_k(series, 50, ks, args.seed, args.device, 1000, 2000)
    print("\nFig. 7.4: open-loop MSE of a K-means MoR (N = 50, 900 training steps)")
    print(f"{'K':>4} {'train MSE':>11} {'test MSE':>11}")
    for row in rows:
        print(f"{row['K']:>4} {row['train_mse']:>11.3e} {row['test_mse']:>11.3e}")
        writer.add_scalar("mackey_glass/open_loop_train_mse", row["train_mse"], row["K"])
        writer.add_scalar("mackey_glass/open_loop_test_mse", row["test_mse"], row["K"])
    out["fig_7_4"] = dict(rows=rows, seconds=time.perf_counter() - start)
    if args.plots:
        from timeseries.plots import open_loop_error_against_components

        figure = open_loop_error_against_components(rows)
        figure.savefig(Path(args.plots) / "mackey-glass-open-loop.png", dpi=120)
        writer.add_figure("mackey_glass/open_loop_against_k", figure)

    # 3. NRMSE84
    start = time.perf_counter()
    esn = ESN(reservoir(nrmse_size, 1, args.seed, args.device, NRMSE_CONFIG), 1, ridge=NRMSE_RIDGE)
    train = series[:, : train_steps + 1]
    esn.fit(train[:, :-1], train[:, 1:], washout=1000)
    error = float(nrmse84(esn, series[:, train_steps + 1 :], blocks=blocks, stride=200)[0])
    seconds = time.perf_counter() - start
    print(
        f"\nNRMSE84, N = {nrmse_size}, {blocks} blocks: {error:.2e} "
        f"(Jaeger & Haas 2004: 6.3e-5) in {seconds:.1f} s"
    )
    writer.add_scalar("mackey_glass/nrmse84", error, nrmse_size)
    out["nrmse84"] = dict(N=nrmse_size, blocks=blocks, value=error, seconds=seconds)
    writer.close()
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
