import pytest
import torch

from timeseries.evaluation import ClosedLoopResult, SweepCell

pytest.importorskip("matplotlib")
from timeseries.plots import (
    closed_loop_attractor,
    echo_response,
    open_loop_error_against_components,
    t_closed_against_components,
)


def test_the_closed_loop_figure_draws_both_attractors_and_the_valid_time():
    t = torch.linspace(0, 20, 500, dtype=torch.float64)
    truth = torch.stack([t.sin(), t.cos(), (2 * t).sin()], -1)
    fig = closed_loop_attractor(truth + 0.01, truth, dt=0.01, lyapunov_exponent=0.9, valid=2.0)
    left, right = fig.axes
    assert (left.get_xlabel(), left.get_ylabel()) == ("x", "z")
    assert right.get_xlabel() == "Lyapunov times"
    assert len(left.lines) == 2 and len(right.lines) == 3  # truth, prediction, valid time
    with pytest.raises(ValueError, match="prediction and truth"):
        closed_loop_attractor(truth[:, :2], truth[:, :2], dt=0.01, lyapunov_exponent=0.9)


def test_the_sweep_figure_has_one_line_per_reservoir_size():
    cells = [
        SweepCell(n, k, ClosedLoopResult(torch.full((3, 4), 10 * n + k), horizon=100))
        for n in (50, 100)
        for k in (1, 2, 3)
    ]
    fig = t_closed_against_components(cells)
    (ax,) = fig.axes
    assert ax.get_xlabel() == "mixture components K"
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["N = 50", "N = 100"]


def test_the_open_loop_figure_has_a_training_and_a_test_panel_over_k():
    rows = [dict(K=k, train_mse=1e-3 / k, test_mse=1e-3 + 1e-5 * (k - 4) ** 2) for k in (4, 1, 2)]
    fig = open_loop_error_against_components(rows)
    train, test = fig.axes
    assert [ax.get_title() for ax in fig.axes] == ["(a) training error", "(b) test error"]
    assert list(train.lines[0].get_xdata()) == [1, 2, 4]  # sorted by K
    assert list(test.lines[0].get_ydata()) == [
        r["test_mse"] for r in sorted(rows, key=lambda r: r["K"])
    ]
    assert train.get_yscale() == "log"
    with pytest.raises(ValueError, match="missing \\['test_mse'\\]"):
        open_loop_error_against_components([dict(K=1, train_mse=1.0)])


def test_the_echo_response_figure_has_both_reservoirs_and_their_distance():
    t = torch.arange(1, 101, dtype=torch.float64) * 0.1
    inputs = torch.zeros(2, 100, dtype=torch.float64)
    inputs[:, 20], inputs[0, 50], inputs[1, 50] = 0.5, 0.5, -0.5
    states = torch.randn(2, 100, 12, dtype=torch.float64)
    states[1, :50] = states[0, :50]
    fig = echo_response(t, inputs, states, units=5)
    a, b, gap = fig.axes[:3]
    assert len(a.lines) == len(b.lines) == 5 and a.get_ylim()[0] == -a.get_ylim()[1]
    distance = gap.lines[0].get_ydata()
    assert (distance[:50] == 1e-18).all() and (distance[50:] > 1e-3).all()
    with pytest.raises(ValueError, match="states must be"):
        echo_response(t, inputs, states[:1])
