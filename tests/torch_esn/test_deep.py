import pytest
import torch

from torch_esn import ESN, DeepReservoir, DelayEmbedding, KMeansGate, MixtureOfReadouts, Reservoir


def layers(instances=1):
    return [
        Reservoir(
            1, 40, leak_rate=0.6, input_bias=0.3, instances=instances, seed=0, dtype=torch.float64
        ),
        Reservoir(
            40,
            30,
            leak_rate=0.3,
            input_scale=0.5,
            spectral_radius=0.8,
            instances=instances,
            seed=10,
            dtype=torch.float64,
        ),
    ]


def test_each_layer_is_driven_by_the_states_of_the_one_below():
    bottom, top = layers()
    deep = DeepReservoir([bottom, top])
    u = torch.randn(3, 50, 1, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    states, last = deep(u)
    x1, _ = bottom(u)  # the reference: the layers chained by hand
    x2, _ = top(x1)
    torch.testing.assert_close(states, torch.cat([x1, x2], -1), rtol=0, atol=0)
    torch.testing.assert_close(last, states[:, -1], rtol=0, atol=0)
    h = deep.initial_state(3)
    for t in range(50):  # the step form gives the same states
        h = deep.step(u[:, t], h)
    torch.testing.assert_close(h, last, rtol=0, atol=1e-12)
    again, _ = deep(u[:, 25:], states[:, 24])  # a run continues from a given state
    torch.testing.assert_close(again, states[:, 25:], rtol=0, atol=1e-12)


def test_a_deep_esn_fits_runs_closed_loop_and_takes_a_mixture():
    t = torch.arange(1200, dtype=torch.float64)
    series = (torch.sin(0.2 * t) + 0.5 * torch.sin(0.311 * t)).reshape(1, -1, 1)
    esn = ESN(DeepReservoir(layers()), 1, ridge=1e-8)
    esn.fit(series[:, :999], series[:, 1:1000], washout=100)
    predicted, _ = esn.run(esn.warm_up(series[:, :1000]), 50)
    assert (predicted - series[:, 1000:1050]).abs().max() < 0.1  # of an amplitude of 1.5
    gate = KMeansGate(2, 4, seed=0, dtype=torch.float64)
    mixture = MixtureOfReadouts(gate, 1 + 70, 1, ridge=1e-8, dtype=torch.float64)
    mixed = ESN(DeepReservoir(layers()), 1, readout=mixture, gate_input=DelayEmbedding(4))
    mixed.fit(series[:, :999], series[:, 1:1000], washout=100)
    predicted, _ = mixed.run(mixed.warm_up(series[:, :1000]), 50)
    assert (predicted - series[:, 1000:1050]).abs().max() < 0.1  # of an amplitude of 1.5


def test_layers_that_do_not_stack_are_refused():
    bottom, _ = layers()
    with pytest.raises(ValueError, match="layer 1 takes 1 inputs but layer 0 has 30 units"):
        DeepReservoir([Reservoir(1, 30, seed=0, dtype=torch.float64), bottom])
    with pytest.raises(ValueError, match="instances/dtype/device"):
        DeepReservoir([bottom, Reservoir(40, 10, seed=0)])
    with pytest.raises(TypeError, match="non-empty sequence"):
        DeepReservoir([])


def test_a_one_layer_deep_reservoir_is_the_plain_reservoir():
    res = Reservoir(2, 30, leak_rate=0.4, seed=3, dtype=torch.float64)
    u = torch.randn(2, 40, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    deep_states, deep_last = DeepReservoir([res])(u)
    states, last = res(u)
    assert torch.equal(deep_states, states) and torch.equal(deep_last, last)
