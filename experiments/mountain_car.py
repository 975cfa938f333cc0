"""Chapter 5 in full: Tables 5.1/5.2 over the 31k…155k schedules, the 150-trial comparison,
and significance tests of ESN_lr against the networks.

    python -m experiments.mountain_car                  # every critic at 31k, 30 trials
    python -m experiments.mountain_car --full           # 31k…155k, then 150 trials at 155k
    python -m experiments.mountain_car --critic esn-lr --trials 150 --repeats 5
    python -m experiments.mountain_car --plots figures   # and Fig. 5.5's learning curves
    python -m experiments.mountain_car --list                          # the recipes
    python -m experiments.mountain_car --critic esn-lstd-mor-delay --repeats 5 \
        --variant spectral_radius=0.6 --variant leak_rate=0.5   # the reservoir screened, paired
    torchrun --nproc-per-node 2 -m experiments.mountain_car --critic esn-lr --trials 150 \
        --distributed                         # each row's trials split over the ranks

Each row is a recipe of ``experiments.recipes.RECIPES["mountain-car"]`` (``--critic``) on
problem ``"mountain-car"`` (:func:`experiments.problems.mountain_car`) at one schedule; rows run
side by side in ``--workers`` processes (default: one per core with ``--full``), which
changes no figure, only the wall time. Every trial is seeded ``seed + trial``. EPT is the
per-trial mean of the final five records, reported as a fraction of the value-iteration
optimum of the same dynamics.

``--distributed`` (under ``torchrun``, gloo, on one machine or several): each row's trials
are split into contiguous shares, one per rank (:func:`run_row_over_ranks`), and merged on
every rank; rank 0 prints the tables (no progress bars: the ranks train in silence).
Trial b seeded s runs exactly as one trial seeded s + b, so the merged row equals the row
run whole in one process.

``--variant`` adds rows: each critic again with those reservoir coefficients (α, σ_in, λ)
in place of its recipe's, in ``--change``'s syntax (``NAME=VALUE[,NAME=VALUE…]``). A
trial's seed keys its reservoir draw, so trial b of every row runs the same unit-radius
reservoir, scaled by each row's coefficients, and the same exploration stream: each
``--variant`` row is compared with its recipe's row trial by trial (paired t-test and
Wilcoxon's signed-rank test). Screen on seeds that are not reported.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import as_completed

import torch
from torch.utils.tensorboard import SummaryWriter

from rl.metrics import compare, compare_paired
from rl.optimal import mountain_car_optimum

from .problems import build
from .progress import ProgressBar
from .recipe import RESERVOIR_CRITICS, changed, describe, parse_variant
from .recipes import RECIPES as ALL_RECIPES
from .recipes import recipe_list
from .workers import cores, gather_over_ranks, worker_pool

RECIPES = ALL_RECIPES["mountain-car"]

THESIS = {  # Tables 5.1 / 5.2 at the 155k schedule, ch. 5.3.1: (mean, std, max) EPT
    "table": (49.9, 3.1, 56.5),
    "nn25": (27.9, 8.2, 35.8),
    "nn50": (30.1, 3.2, 36.1),
    "nn-2frame": ("—", "—", "—"),
    "esn-lr": (29.0, 12.3, 42.6),
    "esn-td": (11.74, 2.75, "—"),
    "esn-lr-thesis": (29.0, 12.3, 42.6),
    "esn-lstd": ("—", "—", "—"),
    "esn-td-precond": (11.74, 2.75, "—"),
    "esn-sarsa-lambda": ("—", "—", "—"),
    "table-sarsa-lambda": (49.9, 3.1, 56.5),
    "nn50-sarsa-lambda": (30.1, 3.2, 36.1),
}
TABLE_CRITICS = ["table", "nn25", "nn50", "nn-2frame", "esn-lr"]


def row_recipe(name: str, setting: tuple = ()):
    """Recipe ``name`` with the reservoir coefficients ``setting`` ((name, value) pairs)."""
    return changed(RECIPES[name], dict(setting), name)


def run_row(
    name: str,
    trials: int,
    repeats: int,
    setting: tuple,
    seed: int,
    logdir: str,
    threads=None,
    progress: int | None = None,
) -> dict:
    """One row of the table: a recipe on one schedule, with the reservoir coefficients
    ``setting`` ((name, value) pairs; empty: the recipe's own), logged to its own
    TensorBoard run as it trains. ``threads`` sets torch's thread count (in a worker
    process); ``progress``: a progress bar at this terminal line (None: none)."""
    if threads is not None:
        torch.set_num_threads(threads)
    recipe = row_recipe(name, setting)
    tag = "".join(f"_{k}{v:g}" for k, v in setting)
    writer = SummaryWriter(f"{logdir}/{name}{tag}_n{repeats}_trials{trials}")
    run = build("mountain-car", recipe, trials, repeats=repeats, seed=seed, writer=writer)
    with ProgressBar(run, f"{name}{tag} n={repeats}", progress):
        records, seconds = run.train()
    ept = run.problem.score(records)
    writer.close()
    return dict(
        critic=name,
        setting=dict(setting),
        trials=trials,
        schedule_steps=run.problem.steps,
        repeats=repeats,
        final_five_ept=ept.tolist(),
        mean=float(ept.mean()),
        std=float(ept.std()),
        max=float(ept.max()),
        seconds=seconds,
        records=run.records.tolist(),  # (R, B) goals per 1000 steps, for the figures
    )


def run_row_over_ranks(row: tuple, seed: int, logdir: str, threads=None, group=None) -> dict:
    """Row ``(name, trials, repeats, setting)`` split over the ranks of a
    ``torch.distributed`` process group: rank r trains the r-th contiguous share of the
    trials (seeded from its first trial's seed) and every rank returns the merged row
    (``all_gather_object``), equal to :func:`run_row`'s in one process. Each rank logs its
    share's TensorBoard scalars under ``logdir/rank{r}``. Needs at least as many trials as
    ranks."""
    name, trials, repeats, setting = row

    def share(rank: int, world: int) -> dict:
        if trials < world:
            raise ValueError(f"trials must be at least the {world} ranks, got {trials}")
        lo, hi = trials * rank // world, trials * (rank + 1) // world
        return run_row(name, hi - lo, repeats, setting, seed + lo, f"{logdir}/rank{rank}", threads)

    gathered = gather_over_ranks(share, "run_row_over_ranks", group)
    return merge_shares(gathered)


def merge_shares(parts: list[dict]) -> dict:
    """One row from its shares of the trials, in rank order: the trials side by side, the
    scores over all of them, the time of the slowest share."""
    ept = torch.tensor([e for r in parts for e in r["final_five_ept"]], dtype=torch.float64)
    return dict(
        parts[0],
        trials=len(ept),
        final_five_ept=ept.tolist(),
        mean=float(ept.mean()),
        std=float(ept.std()),
        max=float(ept.max()),
        seconds=max(r["seconds"] for r in parts),
        records=torch.cat([torch.tensor(r["records"]) for r in parts], 1).tolist(),
        shares=len(parts),
    )


def run_rows(rows, workers: int, seed: int, logdir: str, progress: bool = True):
    """Yield the rows' results as they finish: in order in this process, or spread over
    ``workers`` processes (each with its share of the cores), longest runs first; each
    with a progress bar (``progress``)."""
    if workers <= 1:
        for row in rows:
            yield run_row(*row, seed, logdir, progress=0 if progress else None)
        return
    threads = max(1, cores() // workers)
    longest_first = sorted(rows, key=lambda row: -row[2] * (1 + row[1] / 60))
    with worker_pool(workers) as pool:
        futures = [
            pool.submit(run_row, *row, seed, logdir, threads, i if progress else None)
            for i, row in enumerate(longest_first)
        ]
        for future in as_completed(futures):
            yield future.result()


HEADER = (
    f"{'critic':>13} {'trials':>6} {'steps':>7} {'mean EPT':>15} {'max':>6} "
    f"{'mean/opt':>8} {'max/opt':>7} {'time (s)':>8}   thesis @155k mean (max)"
)


def print_row(r: dict, optimum: float) -> None:
    """A row of the table; a ``--variant`` row names its reservoir setting where the thesis's
    figures stand."""
    mean, best = r["mean"], r["max"]
    if r["setting"]:
        last = f"reservoir: {describe(r['setting'])}"
    else:
        thesis = THESIS.get(r["critic"], ("—", "—", "—"))
        last = f"{thesis[0]} ± {thesis[1]} ({thesis[2]})"
    print(
        f"{r['critic']:>13} {r['trials']:>6} {r['schedule_steps']:>7} {mean:>8.1f} ± "
        f"{r['std']:<4.1f} {best:>6.1f} {mean / optimum:>8.2f} {best / optimum:>7.2f} "
        f"{r['seconds']:>8.1f}   {last}",
        flush=True,
    )


def significance(results: list[dict]) -> None:
    """ESN_lr against NN₅₀ and the two-frame NN on each schedule both ran."""
    by_key = {
        (r["critic"], r["schedule_steps"], r["trials"]): r for r in results if not r["setting"]
    }
    lines = []
    for (critic, steps, trials), r in by_key.items():
        if critic != "esn-lr":
            continue
        for other in ("nn50", "nn-2frame"):
            if (other, steps, trials) in by_key:
                c = compare(
                    torch.tensor(r["final_five_ept"]),
                    torch.tensor(by_key[other, steps, trials]["final_five_ept"]),
                )
                r.setdefault("versus", {})[other] = c
                lines.append(
                    f"{steps:>7} esn-lr − {other:<9} {c['difference']:+6.1f} EPT "
                    f"[{c['low']:+.1f}, {c['high']:+.1f}]  Welch p = {c['welch_p']:.1e}  "
                    f"Mann–Whitney p = {c['mann_whitney_p']:.1e}"
                )
    if lines:
        print("\nESN_lr against the networks (difference of mean final-five EPT, 95 % CI):")
        print("\n".join(lines))


def paired_settings(results: list[dict]) -> None:
    """Each ``--variant`` row against its recipe's own row, trial by trial."""
    own = {(r["critic"], r["trials"], r["repeats"]): r for r in results if not r["setting"]}
    lines = []
    for r in results:
        base = own.get((r["critic"], r["trials"], r["repeats"]))
        if not r["setting"] or base is None:
            continue
        c = compare_paired(torch.tensor(r["final_five_ept"]), torch.tensor(base["final_five_ept"]))
        r["versus_recipe"] = c
        lines.append(
            f"{r['schedule_steps']:>7} {r['critic']} [{describe(r['setting'])}] − its recipe: "
            f"{c['difference']:+.2f} ± {c['standard_error']:.2f} EPT, t p = {c['t_p']:.2g}, "
            f"Wilcoxon p = {c['wilcoxon_p']:.2g}"
        )
    if lines:
        print("\nReservoir settings against their recipes (paired by trial, ± standard error):")
        print("\n".join(lines))


def draw_comparisons(results: list[dict], optimum: float, directory) -> None:
    """Fig. 5.5: one figure per schedule and trial count, every critic's learning curve."""
    from rl.plots import critic_comparison, save_figure

    groups: dict[tuple[int, int], dict] = {}
    for r in results:
        label = r["critic"] + (f" ({describe(r['setting'])})" if r["setting"] else "")
        groups.setdefault((r["schedule_steps"], r["trials"]), {})[label] = r["records"]
    for (steps, trials), curves in groups.items():
        figure = critic_comparison(curves, optimum, smooth=3)
        figure.axes[0].set_title(f"Mountain Car, {trials} trials, {steps} steps", fontsize=9)
        figure.tight_layout()
        name = f"mountain-car-critics-{steps // 1000}k-{trials}"
        print(f"figure: {save_figure(figure, directory, name)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--critic", choices=[*RECIPES, "all"], nargs="+", default=["all"])
    parser.add_argument("--list", action="store_true", help="print the recipes")
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--repeats", type=int, nargs="+", default=None, help="n: 31k·n steps")
    parser.add_argument(
        "--full", action="store_true", help="n = 1…5, then 150 ESN_lr and ESN_td trials at n = 5"
    )
    parser.add_argument("--workers", type=int, default=None, help="processes (--full: cores)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--variant",
        dest="settings",
        action="append",
        default=[],
        metavar="NAME=VALUE[,NAME=VALUE…]",
        help="also run every critic with these reservoir coefficients (spectral_radius, "
        "input_scale, leak_rate), paired against its recipe",
    )
    parser.add_argument("--logdir", default="runs/mountain_car")
    parser.add_argument("--json", default=None)
    parser.add_argument("--plots", default=None, help="write Fig. 5.5 per schedule here")
    parser.add_argument(
        "--no-progress", dest="progress", action="store_false", help="no progress bars"
    )
    parser.add_argument(
        "--distributed",
        action="store_true",
        help="under torchrun: split each row's trials over the ranks (gloo)",
    )
    args = parser.parse_args()
    if args.list:
        print(recipe_list("mountain-car"))
        return
    critics = TABLE_CRITICS if "all" in args.critic or args.full else args.critic
    repeats = args.repeats or ([1, 2, 3, 4, 5] if args.full else [1])
    workers = args.workers if args.workers is not None else (cores() if args.full else 1)
    if workers < 1:
        parser.error(f"--workers must be at least 1, got {workers}")
    try:
        settings = [()] + [tuple(parse_variant(text).items()) for text in args.settings]
    except ValueError as error:
        parser.error(str(error))
    if len(settings) > 1 and args.full:
        parser.error("--variant screens the critics of --critic; it does not go with --full")
    no_reservoir = [c for c in critics if RECIPES[c].critic not in RESERVOIR_CRITICS]
    if len(settings) > 1 and no_reservoir:
        parser.error(f"--variant changes a reservoir; --critic {' '.join(no_reservoir)} has none")

    if args.distributed:
        if args.workers is not None:
            parser.error("--distributed splits the trials over the ranks: drop --workers")
        import torch.distributed as dist

        dist.init_process_group("gloo")
        workers, world = 1, dist.get_world_size()
        if args.trials < world:
            parser.error(f"--trials must be at least the {world} ranks, got {args.trials}")
    rows = [(c, args.trials, n, s) for n in repeats for c in critics for s in settings]
    if args.full:  # ch. 5.3.1: 150 trials at the 155k schedule
        rows += [("esn-lr", 150, 5, ()), ("esn-td", 150, 5, ())]
    if args.distributed:
        torch.set_num_threads(1)
        finished = (run_row_over_ranks(row, args.seed, args.logdir, threads=1) for row in rows)
        if dist.get_rank() != 0:  # the other ranks train their shares; rank 0 reports
            for _ in finished:
                pass
            dist.destroy_process_group()
            return
    else:
        finished = run_rows(rows, workers, args.seed, args.logdir, args.progress)
    optimum = mountain_car_optimum(300)
    opt = optimum.escapes_per_1000_steps
    print(
        f"value-iteration optimum (300×300 grid): {optimum.mean_steps:.2f} steps to goal, "
        f"EPT {opt:.1f}"
    )
    print("\n" + HEADER)
    results, start = [], time.perf_counter()
    for r in finished:
        print_row(r, opt)
        results.append(dict(r, optimum_ept=opt))
    if args.distributed:
        dist.destroy_process_group()
    if workers > 1:  # rows came in the order they finished: the table again, in order
        order = {row: i for i, row in enumerate(rows)}
        results.sort(
            key=lambda r: order[r["critic"], r["trials"], r["repeats"], tuple(r["setting"].items())]
        )
        print(f"\nin order ({workers} workers; times are each row's own):\n" + HEADER)
        for r in results:
            print_row(r, opt)
    total = time.perf_counter() - start
    spread = f"{world} ranks" if args.distributed else f"{workers} worker(s)"
    print(f"\nall rows: {total:.0f} s of wall time ({spread})")
    significance(results)
    paired_settings(results)
    if args.plots:
        draw_comparisons(results, opt, args.plots)
    if args.json:
        with open(args.json, "w") as f:
            config = dict(vars(args), recipes={c: repr(RECIPES[c]) for c in critics})
            json.dump(dict(config=config, optimum=vars(optimum), results=results), f, indent=2)


if __name__ == "__main__":
    main()
