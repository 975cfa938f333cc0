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
