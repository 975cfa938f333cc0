import math

import pytest
import torch

from torch_esn import ESN, ClosedLoopState, EmbellishedState, Readout, Reservoir, metrics


def sine(steps, period=25.0):
    t = torch.arange(steps, dtype=torch.float64)
    return (0.5 * torch.sin(2 * math.pi * t / period)).view(1, -1, 1)


def make_esn(**kwargs):
    reservoir = Reservoir(
        1,
        100,
        spectral_radius=0.9,
        leak_rate=0.5,
        input_scale=0.5,
        input_bias=0.2,
        seed=0,
        dtype=torch.float64,
    )
    return ESN(reservoir, 1, ridge=1e-9, **kwargs)


def test_generate_reproduces_a_periodic_signal():
    s = sine(1300)
    esn = make_esn().fit(s[:, :999], s[:, 1:1000], washout=100)
    _, h = esn(s[:, :999])
    generated, _ = esn.generate(300, s[:, 999], h)
    error = (generated - s[:, 1000:1300]).abs().max()
    assert error < 1e-3
    assert metrics.valid_steps(generated, s[:, 1000:1300], 1e-4).item() == 300


def test_embellished_features_and_feedback_model():
    s = sine(1300)
    reservoir = Reservoir(
        1,
        80,
        feedback_size=1,
        feedback_scale=0.3,
        seed=1,
        leak_rate=0.5,
        input_scale=0.5,
        dtype=torch.float64,
    )
    features = EmbellishedState(squares=True, previous_output=True)
    esn = ESN(reservoir, 1, features=features, ridge=1e-9)
    assert esn.readout.in_features == 2 * (1 + 80) + 1
    esn.fit(s[:, :999], s[:, 1:1000], washout=100)
    y_prev = torch.cat([torch.zeros(1, 1, 1, dtype=torch.float64), s[:, 1:999]], 1)
    prediction, h = esn(s[:, :999], y_prev=y_prev)
    assert metrics.nrmse(prediction[:, 100:], s[:, 101:1000]).item() < 1e-2
    generated, _ = esn.generate(100, s[:, 999], h, y_prev=prediction[:, -1])
    assert (generated - s[:, 1000:1100]).abs().max() < 5e-2
    with pytest.raises(ValueError, match="y_prev"):
        esn(s[:, :999])


def test_unbatched_inputs_and_instances():
    s = sine(400)
    esn = make_esn()
    esn.fit(s[0, :399], s[0, 1:400], washout=50)
    y, h = esn(s[0, :399])
    assert y.shape == (399, 1) and h.shape == (100,)

    reservoir = Reservoir(1, 50, instances=3, seed=0, dtype=torch.float64)
    multi = ESN(reservoir, 1, ridge=1e-6)
    u = s[:, :399].expand(3, -1, -1)
    multi.fit(u, s[:, 1:400].expand(3, -1, -1), washout=50)
    for e in range(3):
        single = ESN(Reservoir(1, 50, seed=e, dtype=torch.float64), 1, ridge=1e-6)
        single.fit(u[:1], s[:, 1:400], washout=50)
        torch.testing.assert_close(multi(u)[0][e], single(u[:1])[0][0], rtol=0, atol=1e-8)


def test_state_dict_round_trip_gives_identical_generation():
    s = sine(600)
    a = make_esn().fit(s[:, :499], s[:, 1:500], washout=50)
    b = ESN(Reservoir(1, 100, seed=7, input_bias=0.2, dtype=torch.float64), 1)
    b.load_state_dict(a.state_dict())
    _, h = a(s[:, :499])
    assert torch.equal(a.generate(50, s[:, 499], h)[0], b.generate(50, s[:, 499], h)[0])


def test_bad_arguments():
    s = sine(100)
    esn = make_esn()
    with pytest.raises(ValueError, match="washout"):
        esn.fit(s[:, :99], s[:, 1:], washout=99)
    with pytest.raises(ValueError, match="y must have shape"):
        esn.fit(s[:, :99], s[:, :50])
    wide = ESN(Reservoir(2, 20, density=0.5, seed=0), 1)
    with pytest.raises(ValueError, match="input_size"):
        wide.generate(5, torch.zeros(1, 1), torch.zeros(1, 20))
    with pytest.raises(ValueError, match="feedback_size"):
        ESN(Reservoir(1, 20, density=0.5, feedback_size=2, seed=0), 1)


def feedback_esn():
    reservoir = Reservoir(
        1,
        60,
        feedback_size=1,
        feedback_scale=0.3,
        seed=1,
        leak_rate=0.5,
        input_scale=0.5,
        input_bias=0.2,
        dtype=torch.float64,
    )
    return ESN(reservoir, 1, features=EmbellishedState(previous_output=True), ridge=1e-9)


def test_warm_up_and_run_continue_a_series_with_output_feedback():
    s = sine(900)
    esn = feedback_esn().fit(s[:, :599], s[:, 1:600], washout=100)
    state = esn.warm_up(s[:, :600])
    assert torch.equal(state.u, s[:, 599]) and torch.equal(state.y_prev, s[:, 599])
    run, end = esn.run(state, 200)
    assert (run - s[:, 600:800]).abs().max() < 1e-2  # feedback and ŷ(t−1) were honoured
    # the same loop through generate, from the warmed-up state
    generated, h = esn.generate(200, state.u, state.h, y_prev=state.y_prev)
    assert torch.equal(generated, run) and torch.equal(h, end.h)
    # without the feedback term the loop would be another system: refused, not dropped
    with pytest.raises(ValueError, match=r"state\.y_prev is required"):
        esn.run(ClosedLoopState(state.h, state.u), 10)


def test_closed_loop_keeps_no_graph_unless_asked():
    s = sine(400)
    reservoir = Reservoir(1, 30, learnable=("leak_rate",), seed=0, dtype=torch.float64)
    esn = ESN(reservoir, 1, ridge=1e-8).fit(s[:, :299], s[:, 1:300], washout=50)
    _, h = esn(s[:, :299])
    generated, _ = esn.generate(20, s[:, 299], h.detach())
    assert not generated.requires_grad
    generated, _ = esn.generate(20, s[:, 299], h.detach(), grad=True)
    generated.sum().backward()  # backpropagation through the loop, when asked
    assert reservoir.leak_rate.grad is not None


def test_the_readout_must_match_the_reservoir():
    reservoir = Reservoir(1, 20, instances=2, seed=0)
    with pytest.raises(ValueError, match=r"readout.instances is 1, but this ESN needs 2"):
        ESN(reservoir, 1, readout=Readout(21, 1))
    with pytest.raises(ValueError, match=r"readout.in_features is 5, but this ESN needs 21"):
        ESN(reservoir, 1, readout=Readout(5, 1, instances=2))
    with pytest.raises(TypeError, match="readout protocol"):
        ESN(reservoir, 1, readout=torch.nn.Linear(21, 1))
    with pytest.raises(ValueError, match="gate_features are only read by a gated readout"):
        s = sine(50).float().expand(2, -1, -1)
        ESN(reservoir, 1).fit(s, s, gate_features=torch.zeros(2, 50, 3))


def test_fitting_no_rows_is_refused():
    esn = make_esn()
    empty = torch.zeros(0, 50, 1, dtype=torch.float64)
    with pytest.raises(ValueError, match="no rows"):
        esn.fit(empty, empty)
    with pytest.raises(ValueError, match="washout must be smaller than T = 50"):
        esn.fit(sine(50), sine(50), washout=50)


def test_a_closed_loop_state_with_a_y_prev_of_another_batch_or_dtype_is_named():
    import dataclasses

    reservoir = Reservoir(1, 20, feedback_size=1, seed=0, dtype=torch.float64)
    esn = ESN(reservoir, 1, ridge=1e-6)
    t = torch.arange(300, dtype=torch.float64)
    s = torch.sin(0.2 * t).view(1, -1, 1)
    esn.fit(s[:, :200], s[:, 1:201], washout=20)
    state = esn.warm_up(s[:, :201])
    assert esn.run(state, 3)[0].shape == (1, 3, 1)
    with pytest.raises(ValueError, match=r"state\.y_prev has batch size 2 but state\.u has 1"):
        esn.run(dataclasses.replace(state, y_prev=state.y_prev.repeat(2, 1)), 3)
    with pytest.raises(ValueError, match=r"state\.y_prev has dtype torch\.float32"):
        esn.run(dataclasses.replace(state, y_prev=state.y_prev.float()), 3)
