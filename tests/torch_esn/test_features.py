import pytest
import torch

from torch_esn import DelayEmbedding, EchoStateGate, EmbellishedState, GateFunction, delay_embed


def test_embellished_state_parts_and_order():
    u = torch.tensor([[2.0]])
    x = torch.tensor([[3.0, -1.0]])
    y = torch.tensor([[7.0]])
    assert EmbellishedState()(u, x).tolist() == [[2.0, 3.0, -1.0]]
    assert EmbellishedState(squares=True)(u, x).tolist() == [[2.0, 3.0, -1.0, 4.0, 9.0, 1.0]]
    assert EmbellishedState(input=False, squares=True)(u, x).tolist() == [[3.0, -1.0, 9.0, 1.0]]
    full = EmbellishedState(squares=True, previous_output=True)
    assert full(u, x, y).tolist() == [[2.0, 3.0, -1.0, 4.0, 9.0, 1.0, 7.0]]
    assert full.num_features(1, 2, 1) == 7
    # the thesis's parameter counts: 2 (M + N)
    assert EmbellishedState(squares=True).num_features(3, 100) == 206
    assert EmbellishedState(squares=True).num_features(4, 400) == 808
    assert EmbellishedState(squares=True).state_columns(3, 100) == slice(3, 103)
    with pytest.raises(ValueError, match="y_prev is required"):
        full(u, x)


@pytest.mark.parametrize(
    "flags",
    [
        {},
        {"squares": True},
        {"input": False, "squares": True},
        {"squares": True, "previous_output": True},
    ],
)
def test_embellished_state_columns_slice_z_into_its_parts(flags):
    features = EmbellishedState(**flags)
    u, x, y = torch.randn(2, 3), torch.randn(2, 5), torch.randn(2, 2)
    z = features(u, x, y)
    parts = {"u": u, "x": x, "u2": u * u, "x2": x * x, "y_prev": y}
    columns = features.columns(3, 5, 2)
    assert sum(s.stop - s.start for s in columns.values()) == z.shape[-1]
    for part, columns_of_part in columns.items():
        assert torch.equal(z[:, columns_of_part], parts[part])
    assert columns["x"] == features.state_columns(3, 5)


def test_delay_embedding():
    s = torch.arange(1.0, 6.0).view(5, 1)
    v = delay_embed(s, dim=3, stride=2)
    assert v.tolist() == [[1, 0, 0], [2, 0, 0], [3, 1, 0], [4, 2, 0], [5, 3, 1]]


@pytest.mark.parametrize("dim, stride", [(1, 1), (3, 1), (3, 2), (13, 1)])
def test_delay_embedding_step_by_step_equals_the_sequence(dim, stride):
    s = torch.randn(2, 40, 3, dtype=torch.float64)
    gate = DelayEmbedding(dim, stride)
    whole = gate.sequence(s, None)
    split = 25  # the closed loop continues from a history
    memory = gate.start(s[:, :split], 2)
    for t in range(split, 40):
        v, memory = gate.step(s[:, t], None, memory)
        torch.testing.assert_close(v, whole[:, t], rtol=0, atol=0)
    memory = gate.start(None, 2)  # no history: zeros before, as delay_embed pads
    for t in range(5):
        v, memory = gate.step(s[:, t], None, memory)
        torch.testing.assert_close(v, whole[:, t], rtol=0, atol=0)
    assert gate.num_features(3, 100) == 3 * dim


def test_echo_state_and_function_gates():
    u, x = torch.randn(2, 5, 1), torch.randn(2, 5, 4)
    assert torch.equal(EchoStateGate().sequence(u, x), x)
    assert torch.equal(EchoStateGate().step(u[:, 0], x[:, 0], None)[0], x[:, 0])
    gate = GateFunction(lambda u, x: torch.cat([u, x[..., :1]], -1), size=2)
    assert gate.sequence(u, x).shape == (2, 5, 2)
    assert torch.equal(gate.step(u[:, 3], x[:, 3], None)[0], gate.sequence(u, x)[:, 3])
    with pytest.raises(ValueError, match=r"must return shape \(2, 5, 3\)"):
        GateFunction(lambda u, x: x[..., :2], size=3).sequence(u, x)
    with pytest.raises(TypeError, match="callable"):
        GateFunction(3, size=2)
