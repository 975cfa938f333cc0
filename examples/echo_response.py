"""Thesis Fig. 5.1: how a reservoir echoes its input. Two identical reservoirs start from
the zero state; both receive the same small pulse at 2 s, then at 10 s one receives a
positive and the other a negative pulse of the same size.

    python examples/echo_response.py [--plots figures]

What it shows, and the run checks: the response is deterministic (the two states are
identical, bit for bit, until the inputs differ), unique to the input sequence (they
differ after 10 s) and stable (without input both echoes decay back towards the zero
state — the echo state property). The reservoir is a leaky integrator, λ = Δt / C
(thesis eq. 5.1–5.2), the two sequences one batch of one reservoir.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from torch_esn import Reservoir

DT, SECONDS, PULSE, WIDTH = 0.1, 40.0, 0.5, 1.0  # pulses of 0.5 held for 1 s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--plots", type=Path, help="write the figure here")
    args = parser.parse_args()

    steps = round(SECONDS / DT)
    t = torch.arange(1, steps + 1, dtype=torch.float64) * DT
    u = torch.zeros(2, steps, 1, dtype=torch.float64)  # (B = 2 sequences, T, 1)
    first, second = (
        slice(round(2 / DT), round((2 + WIDTH) / DT)),
        slice(round(10 / DT), round((10 + WIDTH) / DT)),
    )
    u[:, first] = PULSE  # the same pulse for both at 2 s
    u[0, second], u[1, second] = PULSE, -PULSE  # then opposite ones at 10 s
    reservoir = Reservoir(
        1, args.size, spectral_radius=0.9, time_constant=1.0, dt=DT, seed=args.seed,
        dtype=torch.float64,
    )  # fmt: skip
    with torch.no_grad():
        states, _ = reservoir(u)  # (2, T, N)
    gap = (states[0] - states[1]).norm(dim=-1)
    size = states.norm(dim=-1)
    before = t <= 10
    print(f"reservoir: N = {args.size}, λ = Δt / C = {DT}, spectral radius 0.9")
    print(f"silent until the first pulse: max |x| before 2 s = {float(size[:, t < 2].max()):.1e}")
    print(f"deterministic: max ‖x_A − x_B‖ before 10 s = {float(gap[before].max()):.1e}")
    peak = int(gap.argmax())
    print(f"unique: ‖x_A − x_B‖ peaks at {float(gap[peak]):.3f} ({float(t[peak]):.1f} s)")
    print(
        f"stable: at {SECONDS:.0f} s ‖x_A‖ = {float(size[0, -1]):.1e}, ‖x_B‖ = "
        f"{float(size[1, -1]):.1e} (peak {float(size.max()):.3f})"
    )
    if args.plots:
        from timeseries.plots import echo_response

        args.plots.mkdir(parents=True, exist_ok=True)
        path = args.plots / "echo-response.png"
        echo_response(t, u[..., 0], states).savefig(path, dpi=120)
        print(f"figure: {path}")


if __name__ == "__main__":
    main()
