"""Japanese Vowels against its peers, on the same split and machine, in one run: torch_esn's
`SequenceClassifier`, ReservoirPy's own classification recipe, and sktime's MiniRocket.

    python benchmarks/japanese_vowels_peers.py [--reservoirs 10] [--seed 100] [--threads 1]
        [--repeats 3]

* torch_esn: `experiments.japanese_vowels`'s settings (N = 500, the mean and the last state,
  ridge on standardised features), ``--reservoirs`` reservoirs at once and one at a time,
  and one at a time with a float32 reservoir.
* ReservoirPy, its tutorial's recipe: ``Reservoir(500, sr=0.9, lr=0.1)``, the last state of
  each utterance, ``Ridge(ridge=1e-6)`` onto one-hot targets; one reservoir per seed, each
  utterance run from the zero state. Also ReservoirPy with torch_esn's features (mean and
  last state, the same settings), to separate the recipes from the libraries.
* MiniRocket (Dempster et al. 2021; `MiniRocketMultivariateVariable`, sktime's version for
  unequal lengths) + `RidgeClassifierCV`, the usual pairing; seeded by ``--seed``.

Fit time is harvest + readout on the 270 training utterances, from a reservoir already built
and warmed up on both sides (constructed, then run over the first 8 training utterances, as a
user's first harvest builds what each library builds on first use); the building is timed on
its own and shown beside it. The test time is not counted. Every method runs ``--repeats``
rounds; the table holds the medians, and each ratio is taken within a round (side by side)
and shown as the median [range] over the rounds. ``--threads`` sets torch's threads and,
through threadpoolctl, NumPy's and SciPy's BLAS threads.
Needs the ``bench`` (ReservoirPy; numba for MiniRocket) and ``datasets`` (sktime) extras.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
import torch

from experiments.japanese_vowels import POOLING, RIDGE, SETTINGS, STANDARDIZE
from timeseries.datasets import japanese_vowels
from torch_esn import Reservoir, SequenceClassifier

warnings.filterwarnings("ignore")


def sequences(data):
    """Unpadded (T_b, 12) float64 arrays."""
    return [data.values[b, : data.lengths[b]].double().numpy() for b in range(len(data.lengths))]


def ours(train, test, reservoirs: int, seed: int, dtype=torch.float64, together=True):
    """Fit seconds a model with the ``reservoirs`` fitted at once (None unless
    ``together``) and one at a time, the seconds of building a reservoir's weights, and the
    test accuracies of the ones fitted alone."""
    settings = dict(SETTINGS)
    N = settings.pop("hidden_size")

    def fit(E, first):
        def repeat(t):
            return t.repeat(E, *([1] * (t.ndim - 1)))

        start = time.perf_counter()
        reservoir = Reservoir(12, N, instances=E, seed=first, dtype=dtype, **settings)
        model = SequenceClassifier(
            reservoir, 9, pooling=POOLING, readout="ridge", ridge=RIDGE, standardize=STANDARDIZE
        )
        model.features(repeat(train.values[:8].to(dtype)), repeat(train.lengths[:8]))
        built = time.perf_counter() - start

        start = time.perf_counter()
        model.fit(repeat(train.values.to(dtype)), repeat(train.labels), repeat(train.lengths))
        seconds = time.perf_counter() - start
        predicted = model.predict(repeat(test.values.to(dtype)), repeat(test.lengths))
        predicted = predicted.view(E, -1)
        return seconds, built, (predicted == test.labels).double().mean(1)

    alone = [fit(1, seed + e) for e in range(reservoirs)]
    seconds = sum(s for s, _, _ in alone) / reservoirs
    built = sum(b for _, b, _ in alone) / reservoirs
    accuracy = torch.cat([a for _, _, a in alone])
    at_once = fit(reservoirs, seed)[0] / reservoirs if together else None
    return at_once, seconds, built, accuracy


def reservoirpy_recipe(train, test, reservoirs: int, seed: int, features: str):
    from reservoirpy.nodes import Reservoir as RpyReservoir
    from reservoirpy.nodes import Ridge

    x_train, x_test = sequences(train), sequences(test)
    y_train = np.eye(9)[train.labels.numpy()]
    times, builds, accuracies = [], [], []
    for e in range(reservoirs):  # ReservoirPy fits one reservoir at a time
        start = time.perf_counter()
        if features == "last":
            reservoir = RpyReservoir(500, sr=0.9, lr=0.1, seed=seed + e)
            readout = Ridge(ridge=1e-6)
        else:  # torch_esn's settings and features
            reservoir = RpyReservoir(
                SETTINGS["hidden_size"],
                sr=SETTINGS["spectral_radius"],
                lr=SETTINGS["leak_rate"],
                input_scaling=SETTINGS["input_scale"],
                bias=SETTINGS["input_bias"],
                rc_connectivity=SETTINGS["density"],
                seed=seed + e,
            )
            readout = Ridge(ridge=RIDGE * len(x_train))

        def pooled(x, reservoir=reservoir):
            if reservoir.initialized:  # each utterance from the zero state
                reservoir.reset()
            states = reservoir.run(x)
            if features == "last":
                return states[-1:]
            return np.concatenate([states.mean(0, keepdims=True), states[-1:]], 1)

        for x in x_train[:8]:  # its weights are drawn on first use
            pooled(x)
        builds.append(time.perf_counter() - start)
        start = time.perf_counter()
        z = np.concatenate([pooled(x) for x in x_train])
        if features != "last":  # ridge on standardised features, as torch_esn's
            mean, scale = z.mean(0), z.std(0) + 1e-12
            z = (z - mean) / scale
        readout.fit(z, y_train)
        times.append(time.perf_counter() - start)
        z_test = np.concatenate([pooled(x) for x in x_test])
        if features != "last":
            z_test = (z_test - mean) / scale
        predicted = readout.run(z_test).argmax(1)
        accuracies.append(float((predicted == test.labels.numpy()).mean()))
    return float(np.mean(times)), float(np.mean(builds)), np.array(accuracies)


def minirocket(train, test, seed: int):
    import pandas as pd
    from sklearn.linear_model import RidgeClassifierCV
    from sktime.transformations.panel.rocket import MiniRocketMultivariateVariable

    def frame(data):
        rows = [{c: pd.Series(x[:, c]) for c in range(x.shape[1])} for x in sequences(data)]
        return pd.DataFrame(rows)

    x_train, x_test = frame(train), frame(test)
    start = time.perf_counter()
    transform = MiniRocketMultivariateVariable(random_state=seed, pad_value_short_series=0.0)
    z = transform.fit_transform(x_train)
    classifier = RidgeClassifierCV(alphas=np.logspace(-3, 3, 10)).fit(z, train.labels.numpy())
    seconds = time.perf_counter() - start
    accuracy = classifier.score(transform.transform(x_test), test.labels.numpy())
    return seconds, accuracy


def run_all(train, test, E: int, seed: int) -> list[tuple]:
    """(name, fit seconds a model, building seconds or None, test accuracies) per method."""
    rows = []
    per_fit, alone, built, accuracy = ours(train, test, E, seed)
    rows.append(("torch_esn, mean + last state, E at once", per_fit, None, accuracy))
    rows.append(("torch_esn, the same, one reservoir at a time", alone, built, accuracy))
    _, alone, built, accuracy = ours(train, test, E, seed, torch.float32, together=False)
    rows.append(("torch_esn, the same in float32, one at a time", alone, built, accuracy))
    for features, name in (
        ("last", "ReservoirPy, its recipe (last state, N = 500)"),
        ("mean+last", "ReservoirPy, torch_esn's settings and features"),
    ):
        seconds, built, accuracies = reservoirpy_recipe(train, test, E, seed, features)
        rows.append((name, seconds, built, torch.from_numpy(accuracies)))
    seconds, acc = minirocket(train, test, seed)
    rows.append(("sktime MiniRocket + RidgeClassifierCV", seconds, None, torch.tensor([acc])))
    return rows


def main() -> None:
    from threadpoolctl import threadpool_limits

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reservoirs", type=int, default=10)
    parser.add_argument("--seed", type=int, default=100)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=3, help="rounds of every method")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    train, test = japanese_vowels("train"), japanese_vowels("test")
    E, s = args.reservoirs, args.seed
    with threadpool_limits(limits=args.threads):
        rounds = [run_all(train, test, E, s) for _ in range(args.repeats)]

    def median(values):
        return float(np.median(values))

    recipe, same = 3, 4  # ReservoirPy's recipe; ReservoirPy with torch_esn's features
    print(
        f"Japanese Vowels, 270 training / 370 test utterances; seeds {s}…{s + E - 1}; "
        f"{args.threads} thread(s); medians over {args.repeats} rounds of every method "
        "(ratios: per round, side by side)"
    )
    print(
        "| method | test accuracy, mean [min, max] | fit ms a model | building, ms "
        "| ReservoirPy recipe's fit ÷ this, [range] | ReservoirPy's with the same features "
        "÷ this |"
    )
    print("| --- | --- | --- | --- | --- | --- |")
    for m, (name, _, built, acc) in enumerate(rounds[0]):
        seconds = [r[m][1] for r in rounds]
        builds = "—" if built is None else f"{1e3 * median([r[m][2] for r in rounds]):.1f}"
        ratios = [r[recipe][1] / r[m][1] for r in rounds]
        alike = [r[same][1] / r[m][1] for r in rounds]
        acc = acc.double()
        print(
            f"| {name} | {acc.mean():.4f} [{acc.min():.4f}, {acc.max():.4f}] "
            f"| {1e3 * median(seconds):.1f} | {builds} | {median(ratios):.1f}× "
            f"[{min(ratios):.1f}, {max(ratios):.1f}] | {median(alike):.1f}× |"
        )


if __name__ == "__main__":
    main()
