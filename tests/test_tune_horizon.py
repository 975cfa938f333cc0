"""The horizon experiment's gradients: one setting's, whatever the other instance holds."""

import torch

from experiments.tune_horizon import gradients
from torch_esn import Reservoir
from torch_esn.tune import forecast_loss

T = torch.arange(900, dtype=torch.float64)
SERIES = (torch.sin(0.2 * T) * torch.cos(0.031 * T)).unsqueeze(-1)
A = dict(spectral_radius=0.9, leak_rate=0.5, input_scale=0.5, input_bias=0.2, ridge=1e-8)
B = dict(spectral_radius=1.1, leak_rate=0.3, input_scale=0.2, input_bias=0.6, ridge=1e-6)


def stand_in(reservoir, hyper):
    return forecast_loss(reservoir, hyper, SERIES, train=600, washout=50, starts=4, horizon=30)


def test_each_setting_gets_its_own_gradient():
    reservoir = Reservoir(1, 30, input_bias=1.0, instances=2, seed=[0, 0], dtype=torch.float64)
    loss_ab, grad_ab = gradients(stand_in, reservoir, [A, B])
    loss_aa, grad_aa = gradients(stand_in, reservoir, [A, A])
    assert grad_ab.shape == (2, 5)
    torch.testing.assert_close(loss_ab[0], loss_aa[0], rtol=1e-12, atol=0)
    torch.testing.assert_close(grad_ab[0], grad_aa[0], rtol=1e-9, atol=1e-15)
    # the same draw in another slot of the batch: equal up to the loops' rounding growth
    torch.testing.assert_close(grad_aa[0], grad_aa[1], rtol=1e-5, atol=0)
    assert not torch.allclose(grad_ab[0], grad_ab[1])
