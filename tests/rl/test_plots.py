"""Learning-curve figures and saving figures to files and TensorBoard (headless, Agg)."""

import pytest
import torch

pytest.importorskip("matplotlib")
import matplotlib.pyplot as plt

from rl.plots import learning_curve, save_figure


def test_the_learning_curve_draws_mean_best_tenth_and_best_trial():
    records = torch.arange(20, dtype=torch.float64).view(4, 5)  # (R = 4, trials = 5)
    records[:, 3] += 100  # trial 3 is best
    scores = records.mean(0)
    fig = learning_curve(records, scores, minimum_steps=50, thesis=dict(mean=100.0), title="t")
    (ax,) = fig.axes
    lines = {line.get_label(): line for line in ax.lines}
    assert list(lines["best trial"].get_ydata()) == records[:, 3].tolist()
    assert list(lines["mean over trials"].get_ydata()) == records.mean(1).tolist()
    assert list(lines["minimum time"].get_ydata()) == [20.0, 20.0]  # 1000 / 50 goals per 1000
    assert ax.get_xlabel() == "training steps (thousands)" and ax.get_title() == "t"
    plt.close(fig)


def test_save_figure_writes_the_file_and_the_tensorboard_run_and_closes_it(tmp_path):
    from torch.utils.tensorboard import SummaryWriter

    fig = learning_curve(torch.ones(3, 2), torch.ones(2))
    writer = SummaryWriter(tmp_path / "run")
    path = save_figure(fig, tmp_path / "figures", "curve", writer)
    writer.close()
    assert path == tmp_path / "figures" / "curve.png" and path.stat().st_size > 1000
    assert not plt.fignum_exists(fig.number)
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tmp_path / "run"))
    events.Reload()
    assert events.Tags()["images"] == ["curve"]
    other = learning_curve(torch.ones(3, 2), torch.ones(2))
    save_figure(other, tmp_path, "alone")  # without a writer: the file only, still closed
    assert (tmp_path / "alone.png").exists() and not plt.fignum_exists(other.number)


def test_mobility_curves_draw_the_mean_over_trials_per_learner():
    from rl.plots import mobility_curves

    steps = torch.arange(6) * 1000
    events = torch.tensor([[0, 2], [2, 2], [4, 0], [1, 1], [0, 0.0]])  # (R − 1 = 5, B = 2)
    fig = mobility_curves({"table": (steps, events), "esn": (steps, events * 0)})
    (ax,) = fig.axes
    table, esn = ax.lines
    assert table.get_label() == "table" and list(table.get_ydata()) == [1, 2, 2, 1, 0]
    assert esn.get_label() == "esn" and not esn.get_ydata().any()
    assert list(table.get_xdata()) == [1, 2, 3, 4, 5]  # the record each change ends at
    smoothed = mobility_curves({"table": (steps, events)}, smooth=2).axes[0].lines[0]
    assert list(smoothed.get_ydata()) == [1.5, 2, 1.5, 0.5]
    with pytest.raises(ValueError, match="at least one learner"):
        mobility_curves({})
    plt.close("all")


def test_the_critic_comparison_has_a_curve_per_critic_and_the_optimum():
    from rl.plots import critic_comparison

    records = {"table": torch.full((6, 3), 40.0), "esn-lr": torch.full((6, 3), 30.0)}
    fig = critic_comparison(records, optimum=50.0)
    (ax,) = fig.axes
    labels = [line.get_label() for line in ax.lines]
    assert labels == ["table", "esn-lr", "optimum (value iteration)"]
    assert list(ax.lines[0].get_xdata()) == [1, 2, 3, 4, 5, 6]  # thousands of steps
    assert list(ax.lines[1].get_ydata()) == [30.0] * 6
    plt.close("all")


def test_echo_dynamics_draws_a_column_per_phase():
    from rl.plots import echo_dynamics

    phases = [(f"phase {k}", torch.randn(50, 10), torch.randn(50)) for k in range(3)]
    fig = echo_dynamics(phases, units=[1, 4])
    assert len(fig.axes) == 6
    assert [ax.get_title() for ax in fig.axes[:3]] == ["phase 0", "phase 1", "phase 2"]
    assert len(fig.axes[0].lines) == 2 and len(fig.axes[3].lines) == 1
    assert list(fig.axes[1].lines[1].get_ydata()) == phases[1][1][:, 4].tolist()
    with pytest.raises(ValueError, match="echo states must be"):
        echo_dynamics([("bad", torch.randn(50, 10), torch.randn(49))], units=[0])
    plt.close("all")
