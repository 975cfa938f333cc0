import numpy as np
import pytest
import torch
from sklearn.linear_model import Ridge
from sklearn.model_selection import GridSearchCV, TimeSeriesSplit
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.utils.estimator_checks import parametrize_with_checks

from torch_esn import EmbellishedState, Reservoir
from torch_esn.estimators import EXPECTED_FAILED_CHECKS, ESNClassifier, ESNRegressor


@parametrize_with_checks(
    [ESNRegressor(30), ESNClassifier(30)],
    expected_failed_checks=lambda estimator: EXPECTED_FAILED_CHECKS,
)
def test_scikit_learn_estimator_checks(estimator, check):
    check(estimator)


def series(T=400, seed=0):
    g = np.random.default_rng(seed)
    u = g.uniform(-1, 1, size=(T, 2))
    y = np.roll(u[:, 0], 3) + 0.5 * np.roll(u[:, 1], 1)  # needs a memory of three steps
    return u, y


def test_the_regressor_equals_the_core_esn_it_wraps():
    u, y = series()
    model = ESNRegressor(50, leak_rate=0.7, ridge=1e-4, washout=20, random_state=3).fit(u, y)
    reservoir = Reservoir(
        2,
        50,
        spectral_radius=0.9,
        leak_rate=0.7,
        input_scale=1.0,
        input_bias=0.0,
        density=0.1,
        seed=3,
        dtype=torch.float64,
    )
    x, _ = reservoir(torch.tensor(u).unsqueeze(0))
    z = EmbellishedState()(torch.tensor(u).unsqueeze(0), x)[0]
    reference = Ridge(alpha=1e-4 * (len(u) - 20), fit_intercept=True)
    zs = z[20:].numpy()
    mean, std = zs.mean(0), zs.std(0)
    std = np.where(std > 0, std, 1.0)
    reference.fit((zs - mean) / std, y[20:])
    expected = reference.predict((z.numpy() - mean) / std)
    np.testing.assert_allclose(model.predict(u), expected, rtol=1e-7, atol=1e-9)
    assert model.score(u, y) > 0.7  # memory, which a linear model of u(t) alone lacks:
    assert Ridge().fit(u, y).score(u, y) < 0.05


def test_a_grid_search_over_a_pipeline_picks_a_leak_rate():
    u, y = series(600)
    search = GridSearchCV(
        make_pipeline(StandardScaler(), ESNRegressor(40, washout=10)),
        {"esnregressor__leak_rate": [0.3, 1.0], "esnregressor__ridge": [1e-6, 1e-2]},
        cv=TimeSeriesSplit(3),
    ).fit(u, y)
    assert search.best_params_["esnregressor__leak_rate"] in (0.3, 1.0)
    assert search.best_score_ > 0.3


def test_the_classifier_labels_rows_by_their_history():
    g = np.random.default_rng(1)
    u = g.uniform(-1, 1, size=(500, 1))
    labels = np.where(np.roll(u[:, 0], 2) > 0, "up", "down")  # the sign two steps back
    model = ESNClassifier(60, random_state=0).fit(u[:400], labels[:400])
    assert list(model.classes_) == ["down", "up"]
    assert model.score(u[:400], labels[:400]) > 0.9
    with pytest.raises(ValueError, match="washout must lie in"):
        ESNClassifier(20, washout=500).fit(u[:400], labels[:400])
