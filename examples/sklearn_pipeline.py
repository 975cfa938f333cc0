"""Echo state networks as scikit-learn estimators: a Pipeline tuned by GridSearchCV.

    python examples/sklearn_pipeline.py [--seed 0]

The task is NARMA-10: X is the input series u(t) (one column), y the target y(t+1),
which depends on u(t − 9 … t): the reservoir's memory is what makes it predictable. A `Pipeline`
(`StandardScaler` → `ESNRegressor`) is tuned over the leak rate and the ridge by
`GridSearchCV` with `TimeSeriesSplit` (each fold trains on the past and scores on the
stretch after it), then refitted and scored on a held-out stretch, beside a plain
`Ridge` on the same single column (no memory) as the floor.
"""

from __future__ import annotations

import argparse
import time

from sklearn.linear_model import Ridge
from sklearn.model_selection import GridSearchCV, TimeSeriesSplit
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from timeseries.tasks import narma
from torch_esn.estimators import ESNRegressor

STEPS, TEST = 6000, 2000
HIDDEN_SIZE = 200
GRID = {
    "esnregressor__leak_rate": [0.3, 0.6, 1.0],
    "esnregressor__ridge": [1e-8, 1e-6, 1e-4],
}
FOLDS = 3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    u, y = narma(STEPS, 10, seed=args.seed)
    X, target = u[0, :-1].numpy(), y[0, 1:, 0].numpy()  # u(t) → y(t+1)
    X_train, y_train = X[:-TEST], target[:-TEST]
    X_test, y_test = X[-TEST:], target[-TEST:]

    pipeline = make_pipeline(
        StandardScaler(),
        ESNRegressor(
            HIDDEN_SIZE, spectral_radius=0.9, input_bias=0.5, washout=100, random_state=args.seed
        ),
    )
    search = GridSearchCV(pipeline, GRID, cv=TimeSeriesSplit(FOLDS), scoring="r2")
    start = time.perf_counter()
    search.fit(X_train, y_train)
    seconds = time.perf_counter() - start
    print(
        f"GridSearchCV over {len(search.cv_results_['params'])} settings × {FOLDS} folds "
        f"in {seconds:.1f} s"
    )
    results = search.cv_results_
    for params, score in zip(results["params"], results["mean_test_score"], strict=True):
        shown = ", ".join(f"{k.split('__')[1]}={v:g}" for k, v in params.items())
        print(f"  {shown:<32} R² {score:.4f}")
    # The test rows continue from a fresh reservoir state: its first steps are a transient.
    print(f"best {search.best_params_}: held-out R² {search.score(X_test, y_test):.4f}")
    floor = Ridge().fit(X_train, y_train).score(X_test, y_test)
    print(f"memoryless Ridge on u(t): held-out R² {floor:.4f}")


if __name__ == "__main__":
    main()
