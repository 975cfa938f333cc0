"""How far settings can move the Japanese Vowels ensemble: a training-set search, then the
test errors of every setting it visited (a ceiling, never a choice).

    pip install -e ".[datasets,search]"
    python -m experiments.japanese_vowels_ceiling --trials 120 --studies 0 1     # ~10 min

A TPE search (Optuna, seeded by ``--studies``) of the ``--reservoirs``-reservoir ensemble's
stratified 5-fold cross-validation on the 270 training utterances, over N ∈ {200, 500, 1000},
leak, radius, input scale, input bias, pooling (mean+last, mean, points 3/5/8) and ridge,
minimising the held-out folds' hinge loss of the ensemble's mean score (a margin, which
separates settings that make the same number of errors). Reservoir seeds 0 on in the search.
Then every visited setting is fitted on the whole training set (seeds ``--seed`` on, unseen)
and its ensemble scored on the 370 test utterances. The report: the setting training-set CV
would choose (fewest CV errors, ties by hinge) and the hinge's best, with their test errors;
the fewest test errors any visited setting makes — what even a choice by the test set could
reach; and the test utterances the best settings miss.
"""

from __future__ import annotations

import argparse
import collections
import json

import torch

from experiments.japanese_vowels import class_scores, for_each_reservoir
from timeseries.datasets import japanese_vowels
from torch_esn import Reservoir, SequenceClassifier

POOLINGS = ("mean+last", "mean", "points3", "points5", "points8")


def stratified_folds(labels: torch.Tensor, folds: int = 5) -> torch.Tensor:
    """Fold index (B,) of each sequence: each class's sequences dealt round the folds in
    order, so every fold holds ⌊n_c/k⌋ or ⌈n_c/k⌉ of class c."""
    fold = torch.empty_like(labels)
    for c in labels.unique():
        members = (labels == c).nonzero().flatten()
        fold[members] = torch.arange(len(members)) % folds
    return fold


def cross_validate(train, settings: dict, classifier: dict, reservoirs: int, folds: int = 5):
    """(ensemble errors, hinge loss per sequence) of the held-out folds, float32 reservoirs:
    fold f's are seeds 17·f on, so the folds do not share draws."""
    settings = dict(settings)
    N, E, M = settings.pop("hidden_size"), reservoirs, train.values.shape[-1]
    fold = stratified_folds(train.labels, folds)

    def repeat(t):
        return for_each_reservoir(t, E)

    wrong, hinge = 0, 0.0
    for f in range(folds):
        fit, held = fold != f, fold == f
        reservoir = Reservoir(M, N, instances=E, seed=17 * f, dtype=torch.float32, **settings)
        model = SequenceClassifier(reservoir, len(train.classes), **classifier)
        model.fit(repeat(train.values[fit]), repeat(train.labels[fit]), repeat(train.lengths[fit]))
        scores = model.decision_function(repeat(train.values[held]), repeat(train.lengths[held]))
        mean = scores.view(E, int(held.sum()), -1).mean(0)
        y = train.labels[held]
        wrong += int((mean.argmax(-1) != y).sum())
        true = mean[torch.arange(len(y)), y]
        other = mean.scatter(1, y[:, None], float("-inf")).amax(1)
        hinge += float((1 - (true - other)).clamp(min=0).sum())
    return wrong, hinge / len(train.labels)


def setting(params: dict) -> tuple[dict, dict]:
    """The reservoir's and the classifier's keywords of one trial's parameters."""
    pooling = params["pooling"]
    points = pooling.startswith("points")
    reservoir = dict(
        hidden_size=params["N"],
        leak_rate=params["leak"],
        spectral_radius=params["radius"],
        input_scale=params["input_scale"],
        input_bias=params["bias"],
        density=0.1,
    )
    classifier = dict(
        pooling="points" if points else pooling,
        points=int(pooling[6:]) if points else 5,
        readout="ridge",
        ridge=params["ridge"],
        standardize=True,
    )
    return reservoir, classifier


def search(train, trials: int, study_seed: int, reservoirs: int) -> list[dict]:
    """Every trial's parameters with its CV errors and hinge."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)

    def objective(trial):
        params = dict(
            N=trial.suggest_categorical("N", [200, 500, 1000]),
            leak=trial.suggest_float("leak", 0.02, 1.0, log=True),
            radius=trial.suggest_float("radius", 0.1, 1.5),
            input_scale=trial.suggest_float("input_scale", 0.03, 2.0, log=True),
            bias=trial.suggest_float("bias", 0.0, 1.0),
            pooling=trial.suggest_categorical("pooling", POOLINGS),
            ridge=trial.suggest_float("ridge", 1e-5, 1.0, log=True),
        )
        wrong, hinge = cross_validate(train, *setting(params), reservoirs)
        trial.set_user_attr("cv_errors", wrong)
        return hinge

    study = optuna.create_study(sampler=optuna.samplers.TPESampler(seed=study_seed))
    study.enqueue_trial(  # experiments.japanese_vowels's settings
        dict(
            N=500, leak=0.1, radius=0.9, input_scale=0.25, bias=0.5, pooling="mean+last", ridge=5e-3
        )
    )
    study.optimize(objective, n_trials=trials, show_progress_bar=True)
    return [
        {**t.params, "cv_errors": t.user_attrs["cv_errors"], "cv_hinge": t.value}
        for t in study.trials
        if t.value is not None
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=120, help="TPE trials per study")
    parser.add_argument("--studies", type=int, nargs="+", default=[0, 1], help="TPE seeds")
    parser.add_argument("--reservoirs", type=int, default=10)
    parser.add_argument("--seed", type=int, default=100, help="the test fits' first seed")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    from tqdm import tqdm  # Optuna's dependency

    torch.set_num_threads(1)
    train, test = japanese_vowels("train"), japanese_vowels("test")
    rows = [row for s in args.studies for row in search(train, args.trials, s, args.reservoirs)]
    for row in tqdm(rows, desc="test fits"):
        scores = class_scores(train, test, args.reservoirs, args.seed, *setting(row))
        wrong = scores.mean(0).argmax(-1) != test.labels
        row["test_errors"] = int(wrong.sum())
        row["test_missed"] = wrong.nonzero().flatten().tolist()
    by_cv = min(rows, key=lambda r: (r["cv_errors"], r["cv_hinge"]))
    by_hinge = min(rows, key=lambda r: r["cv_hinge"])
    floor = min(r["test_errors"] for r in rows)
    print(f"{len(rows)} settings; ensembles of {args.reservoirs}, test seeds {args.seed} on")
    print(
        f"chosen by CV errors ({by_cv['cv_errors']} of {len(train.labels)}): "
        f"{by_cv['test_errors']} test errors"
    )
    print(f"chosen by CV hinge ({by_hinge['cv_hinge']:.4f}): {by_hinge['test_errors']} test errors")
    print(
        f"fewest test errors of any setting (a choice by the test set): {floor} "
        f"of {len(test.labels)}"
    )
    joint = collections.Counter((r["cv_errors"], r["test_errors"]) for r in rows)
    print("settings by (CV errors, test errors):", dict(sorted(joint.items())))
    missed = collections.Counter()
    for row in sorted(rows, key=lambda r: r["test_errors"])[:12]:
        missed.update(row["test_missed"])
    print("test utterances missed by the 12 best (index: settings):", dict(missed.most_common()))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
