"""Japanese Vowels (Kudo et al. 1999; the classic echo-state classification benchmark):
test errors of `torch_esn.SequenceClassifier` over many reservoirs at once.

    pip install -e ".[datasets]"
    python -m experiments.japanese_vowels --reservoirs 10 --seed 100     # unseen seeds
    python -m experiments.japanese_vowels --validate --reservoirs 5      # a training-set split

270 training and 370 test utterances of 9 speakers, 12 cepstrum channels, 7–29 steps.
Jaeger, Lukoševičius, Popovici & Siewert (Neural Networks 2007) report no test error with
leaky-integrator ESNs. ``--validate`` fits on three quarters of the training set and scores
the other quarter (every fourth utterance), so settings are chosen without the test set.
The settings below were chosen by 5-fold cross-validation on the training set over
reservoir seeds 0–2 (N ∈ {200, 500}, leak, radius, input scale, pooling, ridge); the test
figures use seeds 100 on.
"""

from __future__ import annotations

import argparse
import json

import torch

from timeseries.datasets import japanese_vowels
from torch_esn import Reservoir, SequenceClassifier

SETTINGS = dict(
    hidden_size=500,
    leak_rate=0.1,
    spectral_radius=0.9,
    input_scale=0.25,
    input_bias=0.5,
    density=0.1,
)
# ridge on standardised features: λ per unit of mean squared error (RidgeStatistics.solve)
POOLING, READOUT, RIDGE, STANDARDIZE = "mean+last", "ridge", 5e-3, True


def for_each_reservoir(t: torch.Tensor, reservoirs: int) -> torch.Tensor:
    """``t``'s rows repeated ``reservoirs`` times, instance-major: every reservoir of a
    ``reservoirs``-instance module sees every sequence."""
    return t.repeat(reservoirs, *([1] * (t.ndim - 1)))


def class_scores(train, test, reservoirs: int, seed: int, settings: dict, classifier: dict):
    """Class scores (E, B_test, C) of E reservoirs (seeds ``seed`` on) fitted on ``train``:
    probabilities for the logistic readout, the ridge readout's scores otherwise.
    ``classifier``: :class:`~torch_esn.SequenceClassifier`'s keywords."""
    settings = dict(settings)
    N = settings.pop("hidden_size")
    E = reservoirs
    reservoir = Reservoir(
        train.values.shape[-1], N, instances=E, seed=seed, dtype=torch.float64, **settings
    )
    model = SequenceClassifier(reservoir, len(train.classes), **classifier)

    def repeat(t):
        return for_each_reservoir(t, E)

    model.fit(repeat(train.values), repeat(train.labels), repeat(train.lengths))
    if classifier["readout"] == "logistic":
        scores = model.predict_proba(repeat(test.values), repeat(test.lengths))
    else:
        scores = model.decision_function(repeat(test.values), repeat(test.lengths))
    return scores.view(E, len(test.labels), -1)


def errors(train, test, reservoirs: int, seed: int, settings: dict, classifier: dict):
    """Misclassified test sequences per reservoir (E,), and by the ensemble of the E
    (the class of the largest mean score: :func:`class_scores`)."""
    scores = class_scores(train, test, reservoirs, seed, settings, classifier)
    each = (scores.argmax(-1) != test.labels).sum(1)
    ensemble = int((scores.mean(0).argmax(-1) != test.labels).sum())
    return each, ensemble


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reservoirs", type=int, default=10)
    parser.add_argument("--seed", type=int, default=100)
    parser.add_argument("--validate", action="store_true")
    parser.add_argument("--leak-rate", type=float, default=SETTINGS["leak_rate"])
    parser.add_argument("--input-scale", type=float, default=SETTINGS["input_scale"])
    parser.add_argument("--hidden-size", type=int, default=SETTINGS["hidden_size"])
    parser.add_argument("--pooling", default=POOLING)
    parser.add_argument("--points", type=int, default=5, help="D of --pooling points")
    parser.add_argument("--readout", default=READOUT)
    parser.add_argument("--ridge", type=float, default=RIDGE)
    parser.add_argument("--standardize", action=argparse.BooleanOptionalAction, default=STANDARDIZE)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    settings = {
        **SETTINGS,
        "leak_rate": args.leak_rate,
        "input_scale": args.input_scale,
        "hidden_size": args.hidden_size,
    }
    train, test = japanese_vowels("train"), japanese_vowels("test")
    if args.validate:
        held = torch.arange(len(train.labels)) % 4 == 3

        def part(d, m):
            return type(d)(d.values[m], d.lengths[m], d.labels[m], d.classes, d.name)

        train, test = part(train, ~held), part(train, held)
    classifier = dict(
        pooling=args.pooling,
        points=args.points,
        readout=args.readout,
        ridge=args.ridge,
        standardize=args.standardize,
    )
    wrong, ensemble = errors(train, test, args.reservoirs, args.seed, settings, classifier)
    accuracy = 1 - wrong.double() / len(test.labels)
    print(
        f"{'validation' if args.validate else 'test'} errors of {len(test.labels)} per "
        f"reservoir (seeds {args.seed}…{args.seed + args.reservoirs - 1}): {wrong.tolist()}; "
        f"accuracy mean {accuracy.mean():.4f}, best {accuracy.max():.4f}; the ensemble of "
        f"{args.reservoirs}: {ensemble} errors, accuracy {1 - ensemble / len(test.labels):.4f}"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                dict(settings=settings, errors=wrong.tolist(), ensemble=ensemble, seed=args.seed), f
            )


if __name__ == "__main__":
    main()
