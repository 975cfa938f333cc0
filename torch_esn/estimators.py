r"""Echo state networks as scikit-learn estimators: ``fit``/``predict``/``score``,
``get_params``/``set_params``, usable in ``Pipeline`` and ``GridSearchCV``.

The rows of X are one time series, in order: row t is the input u(t), and the prediction
for row t reads the echo state x(t) of rows 0…t,

.. math:: \hat y(t) = W_{out}\,[u(t), x(t)] + c,

with x from :class:`~torch_esn.Reservoir` and the readout fitted in closed form
(:class:`~torch_esn.Readout`, ridge on standardised features). A row's prediction so
depends on the rows before it: shuffling or subsetting X changes it, which is why the
checks that assume independent rows are listed as expected failures
(:data:`EXPECTED_FAILED_CHECKS`).
"""

from __future__ import annotations

import numpy as np
import torch
from sklearn.base import BaseEstimator, ClassifierMixin, RegressorMixin
from sklearn.preprocessing import LabelBinarizer
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_is_fitted, validate_data

from .features import EmbellishedState
from .readout import Readout
from .reservoir import Reservoir

_ORDER = (
    "the rows are a time series: a row's prediction reads the echo state of the rows "
    "before it, so it changes when rows are shuffled or taken apart"
)
EXPECTED_FAILED_CHECKS = {
    "check_methods_subset_invariance": _ORDER,
    "check_methods_sample_order_invariance": _ORDER,
}


class _EchoStateEstimator(BaseEstimator):
    """What the regressor and the classifier share: the reservoir, its states and the
    fitted readout, all float64."""

    def __init__(
        self,
        hidden_size: int = 100,
        *,
        spectral_radius: float = 0.9,
        leak_rate: float = 1.0,
        input_scale: float = 1.0,
        input_bias: float = 0.0,
        density: float = 0.1,
        ridge: float = 1e-6,
        washout: int = 0,
        squares: bool = False,
        random_state: int = 0,
    ) -> None:
        self.hidden_size = hidden_size
        self.spectral_radius = spectral_radius
        self.leak_rate = leak_rate
        self.input_scale = input_scale
        self.input_bias = input_bias
        self.density = density
        self.ridge = ridge
        self.washout = washout
        self.squares = squares
        self.random_state = random_state

    def _reservoir(self, features: int) -> Reservoir:
        if isinstance(self.random_state, (np.random.RandomState, np.random.Generator)):
            raise ValueError("random_state must be an int (the reservoir's seed)")
        return Reservoir(
            features,
            self.hidden_size,
            spectral_radius=self.spectral_radius,
            leak_rate=self.leak_rate,
            input_scale=self.input_scale,
            input_bias=self.input_bias,
            density=self.density,
            seed=0 if self.random_state is None else int(self.random_state),
            dtype=torch.float64,
        )

    def _features(self, X: np.ndarray) -> torch.Tensor:
        """z(t) = [u(t), x(t)] (and their squares with ``squares``), (T, F)."""
        u = torch.tensor(X, dtype=torch.float64).unsqueeze(0)
        with torch.no_grad():
            x, _ = self.reservoir_(u)
            return self.embellish_(u, x)[0]

    def _fit_scores(self, X: np.ndarray, targets: np.ndarray):
        washout = int(self.washout)
        if not 0 <= washout < len(X):
            raise ValueError(f"washout must lie in [0, {len(X)}) for {len(X)} rows, got {washout}")
        self.reservoir_ = self._reservoir(X.shape[1])
        self.embellish_ = EmbellishedState(squares=self.squares)
        z = self._features(X)
        self.readout_ = Readout(z.shape[-1], targets.shape[1], dtype=torch.float64)
        y = torch.tensor(targets, dtype=torch.float64)
        rows = z[washout:]
        statistics = self.readout_.statistics(rows, y[washout:])
        self.readout_.fit_statistics(statistics, ridge=self.ridge, standardize=True)

    def _scores(self, X) -> np.ndarray:
        check_is_fitted(self, "readout_")
        X = validate_data(self, X, reset=False, dtype=np.float64)
        with torch.no_grad():
            return self.readout_(self._features(X)).numpy()


class ESNRegressor(RegressorMixin, _EchoStateEstimator):
    """An echo state network regressor: X (n_samples, n_features) rows of one time series,
    y (n_samples,) or (n_samples, n_targets).

    Parameters:
        hidden_size: N, reservoir units.
        spectral_radius, leak_rate, input_scale, input_bias, density: the reservoir's
            (:class:`~torch_esn.Reservoir`).
        ridge: λ on standardised features (per unit of mean squared error).
        washout: leading rows left out of the fit (the reservoir's transient).
        squares: features [u, x, u², x²] instead of [u, x].
        random_state: the reservoir's seed (an int: every fit draws the same reservoir).

    Attributes (after ``fit``): ``reservoir_``, ``readout_``, ``n_features_in_``.

    Example::

        model = ESNRegressor(200, leak_rate=0.3).fit(u_train, y_train)
        model.score(u_test, y_test)  # R², with the test rows continuing a fresh reservoir
    """

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        return tags

    def fit(self, X, y) -> ESNRegressor:
        X, y = validate_data(self, X, y, multi_output=True, y_numeric=True, dtype=np.float64)
        self._single_output = y.ndim == 1
        self._fit_scores(X, y.reshape(len(y), -1))
        return self

    def predict(self, X) -> np.ndarray:
        scores = self._scores(X)
        return scores[:, 0] if self._single_output else scores


class ESNClassifier(ClassifierMixin, _EchoStateEstimator):
    """An echo state network classifier of each row of one time series: one-hot targets
    fitted by ridge, the class of the largest score predicted (as scikit-learn's
    ``RidgeClassifier`` does on its features). Parameters as :class:`ESNRegressor`'s.

    Attributes (after ``fit``): ``classes_``, ``reservoir_``, ``readout_``,
    ``n_features_in_``.
    """

    def fit(self, X, y) -> ESNClassifier:
        X, y = validate_data(self, X, y, dtype=np.float64)
        check_classification_targets(y)
        self._binarizer = LabelBinarizer(pos_label=1, neg_label=-1)
        targets = self._binarizer.fit_transform(y).astype(np.float64)
        self.classes_ = self._binarizer.classes_
        if len(self.classes_) == 2:  # LabelBinarizer gives one column for two classes
            targets = np.concatenate([-targets, targets], 1)
        self._fit_scores(X, targets if len(self.classes_) > 1 else np.ones((len(y), 1)))
        return self

    def decision_function(self, X) -> np.ndarray:
        """Each class's score, (n_samples, n_classes) (n_samples,) for two classes: the
        second's score minus the first's."""
        scores = self._scores(X)
        if len(self.classes_) == 2:
            return scores[:, 1] - scores[:, 0]
        return scores if len(self.classes_) > 2 else scores[:, 0]

    def predict(self, X) -> np.ndarray:
        scores = self._scores(X)
        if len(self.classes_) == 1:
            return np.full(len(scores), self.classes_[0])
        return self.classes_[scores.argmax(1)]
