"""An ESN as a layer inside your own nn.Module, trained end to end by gradient descent.

    python examples/custom_model.py [--steps 200] [--logdir runs/custom_model]

The task needs memory on a time scale the initial reservoir lacks: the target is an
exponential moving average of white-noise input, y(t) = 0.95 y(t−1) + 0.05 u(t). The
reservoir's leak rate and spectral radius are learnable (``learnable=...``); Adam tunes
them together with an ``nn.Linear`` head through backpropagation through time. The script
prints the loss and the learned coefficients, and logs them to TensorBoard
(``tensorboard --logdir runs``).
"""

from __future__ import annotations

import argparse

import torch
from torch import nn
from torch.utils.tensorboard import SummaryWriter

from torch_esn import Reservoir


class Smoother(nn.Module):
    """u (B, T, 1) → ŷ (B, T, 1): a learnable reservoir followed by a linear head."""

    def __init__(self, hidden_size: int = 50, seed: int = 0) -> None:
        super().__init__()
        self.reservoir = Reservoir(
            1,
            hidden_size,
            leak_rate=0.9,
            spectral_radius=0.5,
            density=0.2,
            learnable=("leak_rate", "spectral_radius"),
            seed=seed,
        )
        self.head = nn.Linear(hidden_size, 1)

    def forward(self, u: torch.Tensor) -> torch.Tensor:
        states, _ = self.reservoir(u)
        return self.head(states)


def batch(size: int, steps: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    u = torch.randn(size, steps, 1, generator=generator)
    y = torch.zeros_like(u)
    for t in range(1, steps):
        y[:, t] = 0.95 * y[:, t - 1] + 0.05 * u[:, t]
    return u, y * 4  # scaled to unit-ish variance


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--logdir", type=str, default="runs/custom_model")
    args = parser.parse_args()

    torch.manual_seed(args.seed)
    generator = torch.Generator().manual_seed(args.seed)
    model = Smoother(seed=args.seed)
    optimizer = torch.optim.Adam(model.parameters(), lr=0.02)
    writer = SummaryWriter(args.logdir)
    test_u, test_y = batch(64, 200, generator)
    washout = 50

    def test_loss() -> float:
        with torch.no_grad():
            return nn.functional.mse_loss(model(test_u)[:, washout:], test_y[:, washout:]).item()

    print(f"{'step':>5} {'test MSE':>9} {'leak rate':>10} {'spectral radius':>16}")
    for step in range(args.steps + 1):
        if step % 40 == 0:
            res = model.reservoir
            print(
                f"{step:>5} {test_loss():>9.4f} {res.leak_rate.item():>10.3f} "
                f"{res.spectral_radius.item():>16.3f}"
            )
        u, y = batch(16, 150, generator)
        loss = nn.functional.mse_loss(model(u)[:, washout:], y[:, washout:])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        with torch.no_grad():  # keep the update a leaky integrator and the reservoir stable
            model.reservoir.leak_rate.clamp_(0.01, 1.0)
            model.reservoir.spectral_radius.clamp_(0.0, 1.0)
        writer.add_scalar("train/loss", loss.item(), step)
        writer.add_scalar("reservoir/leak_rate", model.reservoir.leak_rate.item(), step)
        writer.add_scalar("reservoir/spectral_radius", model.reservoir.spectral_radius.item(), step)
    writer.add_scalar("test/mse", test_loss(), args.steps)
    writer.close()
    print(f"TensorBoard logs in {args.logdir}")


if __name__ == "__main__":
    main()
