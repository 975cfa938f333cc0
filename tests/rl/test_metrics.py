import torch

from rl.metrics import EscapeRecorder, compare, final_five


def test_escape_recorder_and_final_five():
    recorder = EscapeRecorder(2, every=10)
    for t in range(70):
        recorder.update(torch.tensor([t % 5 == 0, t % 10 == 0]))
    assert recorder.records.shape == (7, 2)
    assert final_five(recorder.records).tolist() == [2.0, 1.0]


def test_compare_matches_scipy_and_orders_groups():
    from scipy import stats

    g = torch.Generator().manual_seed(0)
    a = 30 + 3 * torch.randn(30, generator=g, dtype=torch.float64)
    b = 20 + 8 * torch.randn(25, generator=g, dtype=torch.float64)
    result = compare(a, b)
    assert result["welch_p"] == stats.ttest_ind(a.numpy(), b.numpy(), equal_var=False).pvalue
    assert result["low"] < result["difference"] < result["high"]
    assert result["welch_p"] < 1e-3 and result["mann_whitney_p"] < 1e-3  # 10 apart: clear
    same = compare(a, a.flip(0))
    assert same["welch_p"] > 0.99 and abs(same["difference"]) < 1e-12


def test_compare_paired_against_a_hand_worked_case():
    from scipy import stats

    from rl.metrics import compare_paired

    a = torch.tensor([3.0, 5.0, 4.0, 8.0])
    b = torch.tensor([1.0, 4.0, 1.0, 4.0])  # differences 2, 1, 3, 4: mean 2.5, sd √(5/3)
    result = compare_paired(a, b)
    assert result["difference"] == 2.5
    assert abs(result["standard_error"] - (5 / 3) ** 0.5 / 2) < 1e-12
    t = 2.5 / ((5 / 3) ** 0.5 / 2)
    assert abs(result["t_p"] - 2 * stats.t.sf(t, 3)) < 1e-12
    assert result["wilcoxon_p"] == 0.125  # all four differences positive: 2 / 2⁴, exactly
    assert compare_paired(a, a)["t_p"] == 1.0
    assert compare_paired(a + 1, a)["t_p"] == 0.0  # the same difference everywhere


def test_compare_paired_names_mismatched_shapes():
    import pytest

    from rl.metrics import compare_paired

    with pytest.raises(ValueError, match=r"shapes \(3,\) and \(2,\)"):
        compare_paired(torch.ones(3), torch.ones(2))


def test_episode_recorder_and_settled_steps_per_goal_by_hand():
    import math

    import pytest

    from rl.metrics import EpisodeRecorder, settled_steps_per_goal

    recorder = EpisodeRecorder(3)
    lengths = torch.tensor([80, 7, 5])
    recorder.update(torch.tensor([True, False, True]), torch.tensor([True, False, False]), lengths)
    recorder.update(torch.tensor([False, False, False]), torch.tensor([False] * 3), lengths)
    recorder.update(torch.tensor([True, True, False]), torch.tensor([True, True, False]), lengths)
    assert recorder.per_trial() == [[80, 80], [7], [5]]
    assert recorder.per_trial(goals_only=True) == [[80, 80], [7], []]
    copy = EpisodeRecorder(3)
    copy.load_state_dict(recorder.state_dict())
    assert copy.per_trial() == recorder.per_trial()
    with pytest.raises(ValueError, match="state records 3 trials"):
        EpisodeRecorder(2).load_state_dict(recorder.state_dict())
    with pytest.raises(ValueError, match=r"done must have shape \(3,\)"):
        recorder.update(torch.tensor([True]), torch.tensor([True]), lengths)

    # trial 0 settled at 80 steps with one broken episode, trial 1 at 100, trial 2 never
    # at the goal: median EPT (12.5 + 10 + 0) / 3, shortest (1000 / 78 + 1000 / 90) / 3
    settled = settled_steps_per_goal([[80, 900, 80, 78], [100, 90, 100], []])
    assert math.isclose(settled["median"], 1000 / (22.5 / 3))
    assert math.isclose(settled["shortest"], 3000 / (1000 / 78 + 1000 / 90))
    assert settled_steps_per_goal([[], []])["median"] == math.inf
    from rl.metrics import settled_ept

    per_trial = settled_ept([[80, 900, 80, 78], [100, 90, 100], []], "shortest")
    assert per_trial.tolist() == [1000 / 78, 1000 / 90, 0.0]
    with pytest.raises(ValueError, match="pick must be 'median' or 'shortest', got 'mean'"):
        settled_ept([[80]], "mean")
    with pytest.raises(ValueError, match="at least one trial"):
        settled_steps_per_goal([])


def _residual_sum(design: torch.Tensor, y: torch.Tensor) -> float:
    solution = torch.linalg.lstsq(design, y.unsqueeze(-1), driver="gelsd").solution
    return float(((design @ solution).squeeze(-1) - y).pow(2).sum())


def test_two_way_variance_against_nested_least_squares_models():
    """F of each factor is the extra sum of squares its indicator columns explain beyond the
    other factor's, over the additive model's residual mean square (regressions fitted by
    torch.linalg.lstsq, not the table's means)."""
    import pytest
    from scipy import stats

    from rl.metrics import two_way_variance

    g = torch.Generator().manual_seed(3)
    R, E = 6, 5
    rows = torch.randn(R, 1, generator=g, dtype=torch.float64)  # a real row effect
    table = 2.0 * rows + torch.randn(R, E, generator=g, dtype=torch.float64)
    result = two_way_variance(table)

    y = table.flatten()
    r_of = torch.arange(R).repeat_interleave(E)
    e_of = torch.arange(E).repeat(R)
    one = torch.ones(R * E, 1, dtype=torch.float64)
    row_columns = torch.nn.functional.one_hot(r_of, R)[:, 1:].double()
    col_columns = torch.nn.functional.one_hot(e_of, E)[:, 1:].double()
    full = _residual_sum(torch.cat([one, row_columns, col_columns], 1), y)
    df_pair = (R - 1) * (E - 1)
    for name, without, df in (
        ("rows", torch.cat([one, col_columns], 1), R - 1),
        ("columns", torch.cat([one, row_columns], 1), E - 1),
    ):
        F = (_residual_sum(without, y) - full) / df / (full / df_pair)
        assert result[name]["F"] == pytest.approx(F, rel=1e-9)
        assert result[name]["p"] == pytest.approx(stats.f.sf(F, df, df_pair), rel=1e-9)
        assert result[name]["df"] == (df, df_pair)
    shares = result["rows"]["share"] + result["columns"]["share"] + result["pair"]["share"]
    assert shares == pytest.approx(1.0)
    assert result["rows"]["p"] < 0.01 and result["rows"]["share"] > 0.5  # the planted effect
    assert result["rows"]["share"] <= result["rows"]["share_upper"] < 1
    with pytest.raises(ValueError, match=r"R, E >= 2, got shape \(1, 5\)"):
        two_way_variance(table[:1])
    additive = rows + torch.arange(E, dtype=torch.float64)
    with pytest.raises(ValueError, match="additive"):
        two_way_variance(additive)
