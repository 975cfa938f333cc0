"""The command line of a Mountain Car variant screen: each variant a recipe that changes
one thing, trained and printed as a row of a markdown table."""

from __future__ import annotations

from .problems import build, mountain_car


def screen(variants: dict, description: str, heading: str) -> None:
    """The command line of a variant screen: ``variants`` maps a name to (what changes,
    recipe); each chosen variant is trained and printed as a row of a markdown table.
    ``heading`` is formatted with ``trials``, ``steps``, ``seed`` and ``optimum``."""
    import argparse

    from rl.optimal import mountain_car_optimum

    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--only", nargs="+", choices=list(variants), default=list(variants))
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    optimum = mountain_car_optimum(300).escapes_per_1000_steps
    steps = mountain_car(args.repeats).steps
    print(heading.format(trials=args.trials, steps=steps, seed=args.seed, optimum=optimum) + "\n")
    print("| variant | change | mean EPT | best | mean/opt | best/opt | time (s) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name in args.only:
        what, recipe = variants[name]
        run = build("mountain-car", recipe, args.trials, repeats=args.repeats, seed=args.seed)
        records, seconds = run.train()
        ept = run.problem.score(records)
        mean, std, best = float(ept.mean()), float(ept.std()), float(ept.max())
        print(
            f"| {name} | {what} | {mean:.1f} ± {std:.1f} | {best:.1f} | {mean / optimum:.2f} "
            f"| {best / optimum:.2f} | {seconds:.0f} |",
            flush=True,
        )
