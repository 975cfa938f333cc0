"""Trial-outcome prediction from the early attractor (thesis ch. 4.6, Fig. 4.11–4.12).

    python -m experiments.outcome_prediction                  # 1000 trials, 155k steps
    python -m experiments.outcome_prediction --trials 200 --json out.json --plots figures
    python -m experiments.outcome_prediction --recipe nn50-thesis   # the thesis's learner

B full-state NN₅₀ learners (our chapter-5 recipe: SARSA rate 1, γ 0.95, held exploration,
goal shaping; or ``nn50-thesis``, the thesis's: one-step exploration, no shaping, random
steps not trained on) train on Mountain Car while the closed-loop fixed points of each greedy
policy are recorded every 1000 steps. A trial's score is its goals in steps 101k–155k (the
thesis's window); the success threshold is the scores' natural break (two-group Jenks),
which the thesis put at 1500 escapes for its dynamics. For embedding lengths 10k…100k the
fixed-point records are embedded in time and split by K-means (k = 2) — the thesis's
measure — and by a cross-validated logistic regression, which says how early success can
be told at all.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from rl.analysis import natural_break, outcome_components, predict_outcomes, record_fixed_points

from .problems import build
from .recipes import RECIPES

THESIS = "K-means: ≈ 93 % of successful and ≈ 83 % of unsuccessful trials by 45k steps"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=5, help="31k-step schedule repeats")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--recipe", default="nn50", choices=["nn50", "nn50-thesis"], help="the NN₅₀ learner"
    )
    parser.add_argument("--json", type=Path)
    parser.add_argument("--plots", type=Path)
    args = parser.parse_args()
    torch.set_num_threads(1)

    recipe = RECIPES["mountain-car"][args.recipe]
    run = build("mountain-car", recipe, args.trials, repeats=args.repeats, seed=args.seed)
    total = run.problem.steps
    start = time.perf_counter()
    records = record_fixed_points(
        run.trainer, total, every=1000, restarts=run.problem.restarts, shaping=run.shaping
    )
    seconds = time.perf_counter() - start
    window = slice(round(101 / 155 * total / 1000), total // 1000)  # steps 101k–155k
    scores = records.goals[window].sum(0).double()
    threshold = natural_break(scores)
    success = scores >= threshold
    # an embedding of L records covers steps 0 … (L − 1)·1000: 10k … 100k
    lengths = list(range(11, min(101, len(records.steps)) + 1, 5))
    result = predict_outcomes(records, success, lengths, seed=args.seed)

    print(
        f"{args.trials} trials × {total} steps with fixed points every 1000 steps: {seconds:.0f} s"
    )
    print(
        f"goals in steps {window.start}k–{window.stop}k: median {scores.median():.0f}; natural "
        f"break {threshold:.0f}; unsuccessful {100 * (~success).double().mean():.1f} % "
        "(thesis: break 1500, 13.6 % unsuccessful)"
    )
    print("embedding (steps)  K-means success  K-means failure  logistic balanced (5-fold)")
    for step, s, f, b in zip(
        result.steps,
        result.kmeans_success,
        result.kmeans_failure,
        result.logistic_balanced,
        strict=True,
    ):
        print(f"{step:>17}  {s:>15.3f}  {f:>15.3f}  {b:>26.3f}")
    print(f"earliest ≥ 90 % balanced accuracy: {result.earliest(0.9)} steps; thesis: {THESIS}")

    at = min(46, len(records.steps))  # up to step 45k
    components = outcome_components(records, success, at)
    explained = ", ".join(f"{v:.2f}" for v in components.explained.tolist())
    print(
        f"PCA of the embeddings up to step {int(records.steps[at - 1])}: variance explained "
        f"by components 1–4: {explained}"
    )

    if args.json:
        args.json.write_text(
            json.dumps(
                dict(
                    trials=args.trials,
                    steps=total,
                    seconds=seconds,
                    threshold=threshold,
                    unsuccessful=float((~success).double().mean()),
                    prediction=result.__dict__,
                ),
                indent=1,
            )
        )
    if args.plots:
        from rl.plots import outcome_components_figure, outcome_prediction_figure, save_figure

        for name, figure in (
            ("outcome-prediction", outcome_prediction_figure(result, THESIS)),
            ("outcome-components", outcome_components_figure(components)),
        ):
            print(f"figure: {save_figure(figure, args.plots, name)}")


if __name__ == "__main__":
    main()
