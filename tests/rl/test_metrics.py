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
    with pytest.raises(ValueError, match="at least one trial"):
        settled_steps_per_goal([])
