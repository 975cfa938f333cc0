"""A readout fitted over rows harvested by several processes, with torch.distributed.

    torchrun --nproc-per-node 2 examples/distributed_fit.py            # one machine, 2 processes
    torchrun --nnodes 2 --node-rank 0 --nproc-per-node 2 \\
        --master-addr HOST0 --master-port 29500 examples/distributed_fit.py   # on machine 0
    torchrun --nnodes 2 --node-rank 1 --nproc-per-node 2 \\
        --master-addr HOST0 --master-port 29500 examples/distributed_fit.py   # on machine 1
    python examples/distributed_fit.py                                 # one process
    torchrun --nproc-per-node 2 examples/distributed_fit.py --series 1000   # 1.9M rows

Each process harvests the echo states of its own share of Mackey-Glass series (τ = 17,
different initial histories) and computes the readout's sufficient statistics; an
all-reduce sums them (:func:`torch_esn.distributed.fit_distributed`) and every process
solves the same system, so every process ends with the readout of all the rows — the one a
single process fitting everything would get. gloo on CPUs, NCCL on GPUs (``--backend``).
Rank 0 prints the seconds of the harvest and the fit (from a barrier to a barrier).
"""

from __future__ import annotations

import argparse
import os
import time

import torch
import torch.distributed as dist

from timeseries.systems import mackey_glass
from torch_esn import EmbellishedState, Readout, Reservoir
from torch_esn.distributed import fit_distributed

# ---------------------------------------------------------------- hyperparameters
SERIES = 8  # training series in all, spread over the processes
STEPS, WASHOUT = 2000, 100
RESERVOIR = dict(spectral_radius=0.9, leak_rate=0.3, input_scale=0.5, input_bias=0.5, density=0.1)
HIDDEN, RIDGE = 200, 1e-6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backend", default="gloo", choices=["gloo", "nccl"])
    parser.add_argument("--series", type=int, default=SERIES, help="training series in all")
    args = parser.parse_args()
    distributed = "WORLD_SIZE" in os.environ  # set by torchrun
    if distributed:
        dist.init_process_group(args.backend)
    rank = dist.get_rank() if distributed else 0
    world = dist.get_world_size() if distributed else 1
    torch.set_num_threads(1)

    # the same reservoir on every process (its seed), each process its share of the series
    reservoir = Reservoir(1, HIDDEN, seed=0, dtype=torch.float64, **RESERVOIR)
    features = EmbellishedState()
    series = mackey_glass(STEPS + 1, batch=args.series, initial=None, seed=1)  # (S, T, 1)
    mine = series[rank::world]
    if distributed:
        dist.barrier()
    start = time.perf_counter()
    with torch.no_grad():
        x, _ = reservoir(mine[:, :-1])
        z = features(mine[:, :-1], x)[:, WASHOUT:].reshape(-1, 1 + HIDDEN)
    y = mine[:, 1 + WASHOUT :].reshape(-1, 1)  # one-step-ahead targets
    readout = Readout(1 + HIDDEN, 1, dtype=torch.float64)
    if distributed:
        fit_distributed(readout, z, y, ridge=RIDGE)
    else:
        readout.fit(z, y, ridge=RIDGE)
    if distributed:
        dist.barrier()
    seconds = time.perf_counter() - start

    test = mackey_glass(STEPS + 1, initial=0.9, seed=2)
    with torch.no_grad():
        x, _ = reservoir(test[:, :-1])
        prediction = readout(features(test[:, :-1], x))[:, WASHOUT:]
    target = test[:, 1 + WASHOUT :]
    nrmse = float(((prediction - target).pow(2).mean() / target.var()).sqrt())
    print(
        f"process {rank} of {world}: {len(mine)} series, {len(z)} rows; "
        f"one-step NRMSE on a test series {nrmse:.2e}"
        + (f"; harvest and fit {seconds:.2f} s" if rank == 0 else "")
    )
    if distributed:
        dist.destroy_process_group()


if __name__ == "__main__":
    main()
