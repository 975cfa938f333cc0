import numpy as np
import pytest
import torch
from sklearn.linear_model import LogisticRegression, Ridge

from torch_esn import Reservoir
from torch_esn.classification import SequenceClassifier
from torch_esn.statistics import RidgeStatistics


def reservoir(instances=1, seed=0):
    return Reservoir(
        2,
        30,
        instances=instances,
        density=0.2,
        leak_rate=0.5,
        input_scale=0.8,
        input_bias=0.3,
        seed=seed,
        dtype=torch.float64,
    )


def data(B=40, T=25, seed=0):
    """Padded sequences of random lengths whose class is the sign pattern of their mean."""
    g = torch.Generator().manual_seed(seed)
    lengths = torch.randint(8, T + 1, (B,), generator=g)
    u = torch.randn(B, T, 2, generator=g, dtype=torch.float64)
    labels = torch.zeros(B, dtype=torch.int64)
    for b in range(B):  # the reference labels, one sequence at a time
        m = u[b, : lengths[b]].mean(0)
        labels[b] = int(m[0] > 0) + 2 * int(m[1] > 0)
        u[b, lengths[b] :] = 99.0  # padding: must not matter
    return u, lengths, labels


def at_points(x: np.ndarray, points: int) -> np.ndarray:
    """x (T, N) at D equally spaced points of [1, T], each unit by np.interp."""
    T = len(x)
    where = np.linspace(0, T - 1, points)
    return np.stack([np.interp(where, np.arange(T), unit) for unit in x.T], 1).ravel()


def pooled_by_hand(res, u, lengths, pooling):
    """The features by running each unpadded sequence alone."""
    rows = []
    for b in range(len(u)):
        x, _ = res(u[b : b + 1, : lengths[b]])
        last, mean = x[0, -1], x[0].mean(0)
        if pooling == "points":
            rows.append(torch.from_numpy(at_points(x[0].numpy(), 5)))
            continue
        rows.append({"last": last, "mean": mean, "mean+last": torch.cat([mean, last])}[pooling])
    return torch.stack(rows).numpy()


@pytest.mark.parametrize("pooling", ["last", "mean", "mean+last", "points"])
def test_the_ridge_readout_equals_scikit_learns_ridge_on_the_pooled_states(pooling):
    u, lengths, labels = data()
    model = SequenceClassifier(reservoir(), 4, pooling=pooling, ridge=0.1).fit(u, labels, lengths)
    z = pooled_by_hand(model.reservoir, u, lengths, pooling)
    reference = Ridge(alpha=0.1).fit(z, np.eye(4)[labels.numpy()])
    np.testing.assert_allclose(
        model.decision_function(u, lengths).numpy(), reference.predict(z), rtol=1e-8, atol=1e-10
    )


def test_points_are_the_states_at_equally_spaced_points_in_time_order():
    u, lengths, _ = data(B=12)
    lengths[:3] = torch.tensor([1, 2, 3])  # one step: every point on it; two: between them
    model = SequenceClassifier(reservoir(), 4, pooling="points", points=4)
    z, _ = model.features(u, lengths)
    for b in range(len(u)):
        x, _ = model.reservoir(u[b : b + 1, : lengths[b]])
        np.testing.assert_allclose(z[b, 0].numpy(), at_points(x[0].numpy(), 4), rtol=1e-12)


def test_votes_sum_a_per_step_readout_over_each_sequence():
    u, lengths, labels = data()
    model = SequenceClassifier(reservoir(), 4, pooling="votes", ridge=0.1).fit(u, labels, lengths)
    steps, targets, owner = [], [], []
    for b in range(len(u)):
        x, _ = model.reservoir(u[b : b + 1, : lengths[b]])
        steps.append(x[0].numpy())
        targets += [int(labels[b])] * int(lengths[b])
        owner += [b] * int(lengths[b])
    steps = np.concatenate(steps)
    reference = Ridge(alpha=0.1).fit(steps, np.eye(4)[targets])
    summed = np.zeros((len(u), 4))
    np.add.at(summed, owner, reference.predict(steps))
    np.testing.assert_allclose(
        model.decision_function(u, lengths).numpy(), summed, rtol=1e-8, atol=1e-8
    )


def test_the_logistic_readout_equals_scikit_learns_and_gives_probabilities():
    u, lengths, labels = data()
    lam = 0.05
    model = SequenceClassifier(reservoir(), 4, pooling="mean", readout="logistic", ridge=lam)
    model.fit(u, labels, lengths)
    z = pooled_by_hand(model.reservoir, u, lengths, "mean")
    # scikit-learn minimises ½‖W‖² + C Σ log-loss: the same optimum for C = 1 / (2λ)
    reference = LogisticRegression(C=1 / (2 * lam), tol=1e-10, max_iter=5000).fit(z, labels)
    p = model.predict_proba(u, lengths)
    torch.testing.assert_close(p.sum(-1), torch.ones(len(u), dtype=torch.float64))
    np.testing.assert_allclose(p.numpy(), reference.predict_proba(z), atol=1e-5)
    assert (model.predict(u, lengths) == labels).double().mean() > 0.8
    with pytest.raises(ValueError, match="predict_proba needs readout='logistic'"):
        SequenceClassifier(reservoir(), 4).fit(u, labels, lengths).predict_proba(u, lengths)


def test_many_instances_fit_as_separate_classifiers():
    u, lengths, labels = data(B=40)
    both = SequenceClassifier(reservoir(instances=2, seed=4), 4, ridge=0.1)
    both.fit(u, labels, lengths)
    scores = both.decision_function(u, lengths)
    for e in range(2):
        alone = SequenceClassifier(reservoir(seed=4 + e), 4, ridge=0.1)
        rows = slice(20 * e, 20 * (e + 1))
        alone.fit(u[rows], labels[rows], lengths[rows])
        torch.testing.assert_close(
            scores[rows], alone.decision_function(u[rows], lengths[rows]), rtol=1e-9, atol=1e-10
        )


def test_sequences_run_in_length_groups_give_the_features_of_one_padded_run(monkeypatch):
    monkeypatch.setenv(
        "TORCH_ESN_NATIVE", "0"
    )  # the torch path (the fused one: test_native_pooled)
    u, lengths, _ = data(B=40, T=30)
    lengths[20:] = torch.randint(1, 6, (20,), generator=torch.Generator().manual_seed(1))
    res = reservoir(instances=2)  # the second instance's sequences are all short
    model = SequenceClassifier(res, 4, pooling="mean+last")
    steps = []
    res.register_forward_hook(lambda module, args, out: steps.append(args[0].shape[:2]))
    z, _ = model.features(u, lengths)
    assert len(steps) > 1 and sum(b * t for b, t in steps) < 0.8 * 40 * 30  # each to its longest
    x, _ = res(u)  # one padded run
    valid = (torch.arange(30) < lengths[:, None]).double().unsqueeze(-1)
    mean = (x * valid).sum(1) / lengths[:, None].double()
    last = x[torch.arange(40), lengths - 1]
    torch.testing.assert_close(z[:, 0], torch.cat([mean, last], -1), rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("standardize", [False, True])
def test_the_dual_solve_of_fewer_rows_than_features_equals_the_statistics_solve(standardize):
    from torch_esn.linalg import dual_ridge, standardized_penalty

    g = torch.Generator().manual_seed(3)
    z = torch.randn(2, 12, 40, generator=g, dtype=torch.float64) * torch.linspace(0.1, 5, 40)
    z[..., 7] = 2.5  # a constant feature: collinear with the bias
    y = torch.randn(2, 12, 3, generator=g, dtype=torch.float64)
    stats = RidgeStatistics.from_data(z, y, instances=2)
    primal = stats.solve(0.3, standardize=standardize)
    count = torch.full((2, 1), 12.0, dtype=torch.float64)
    penalty = (
        standardized_penalty(z.var(1, unbiased=False), count)
        if standardize
        else torch.ones(40, dtype=torch.float64)
    )
    torch.testing.assert_close(dual_ridge(z, y, 0.3, penalty), primal, rtol=1e-9, atol=1e-10)


def test_a_classifier_of_fewer_sequences_than_features_fits_the_dual_system():
    u, lengths, labels = data(B=24)
    model = SequenceClassifier(
        reservoir(), 4, pooling="points", points=3, ridge=0.05, standardize=True
    )
    model.fit(u, labels, lengths)  # 24 sequences, 90 features
    z, _ = model.features(u, lengths)
    one_hot = torch.nn.functional.one_hot(labels, 4).double().unsqueeze(1)
    stats = RidgeStatistics.from_data(z.view(1, 24, -1), one_hot.view(1, 24, -1))
    reference = stats.solve(0.05, standardize=True)
    torch.testing.assert_close(model.readout.weight[0], reference[0, :-1].mT, rtol=1e-8, atol=1e-9)
    torch.testing.assert_close(model.readout.bias[0], reference[0, -1], rtol=1e-8, atol=1e-9)


def test_a_dual_system_that_is_not_definite_falls_back_to_the_primal_solve(monkeypatch):
    import torch_esn.classification as classification
    from torch_esn.linalg import dual_ridge

    z = torch.randn(1, 24, 90, generator=torch.Generator().manual_seed(5), dtype=torch.float64)
    failed = lambda k: (k, torch.ones(k.shape[:-2], dtype=torch.int32))  # noqa: E731
    with monkeypatch.context() as patch:
        patch.setattr(torch.linalg, "cholesky_ex", failed)  # LAPACK's info ≠ 0
        assert dual_ridge(z, z[..., :4], 1e-3, torch.ones(90, dtype=torch.float64)) is None
    u, lengths, labels = data(B=24)
    primal = SequenceClassifier(reservoir(), 4, pooling="points", points=3, ridge=1e-3)
    monkeypatch.setattr(classification, "dual_ridge", lambda *args: None)
    primal.fit(u, labels, lengths)
    monkeypatch.undo()
    dual = SequenceClassifier(reservoir(), 4, pooling="points", points=3, ridge=1e-3)
    dual.fit(u, labels, lengths)
    scores = primal.decision_function(u, lengths)
    torch.testing.assert_close(scores, dual.decision_function(u, lengths), rtol=1e-8, atol=1e-9)


def test_bad_lengths_and_labels_are_refused():
    u, lengths, labels = data(B=6)
    model = SequenceClassifier(reservoir(), 4)
    with pytest.raises(ValueError, match=r"lengths must lie in \[1, 25\]"):
        model.fit(u, labels, lengths * 0)
    with pytest.raises(ValueError, match=r"lengths must be an int64 tensor of shape \(6,\)"):
        model.fit(u, labels, lengths.int())
    with pytest.raises(ValueError, match=r"labels must lie in \[0, 4\)"):
        model.fit(u, labels + 4, lengths)
    with pytest.raises(ValueError, match="u must hold at least one sequence"):
        model.fit(u[:0], labels[:0], lengths[:0])
    with pytest.raises(ValueError, match="points must be at least 2, got 1"):
        SequenceClassifier(reservoir(), 4, pooling="points", points=1)
    SequenceClassifier(reservoir(), 4, pooling="last", points=1)  # unused: not checked
    with pytest.raises(ValueError, match="pooling must be one of"):
        SequenceClassifier(reservoir(), 4, pooling="max")
