"""Hyperparameters by gradient against a 200-trial TPE search, side by side in one run.

    python -m experiments.tune_timeseries --size 200 --trials 200 --steps 100 --seeds 0 1 2
    python -m experiments.tune_timeseries --size 200 --mode refine --refine-trials 50
    python -m experiments.tune_timeseries --task narma10 --size 200 --seeds 0 1 2
    python -m experiments.tune_timeseries --task lorenz --size 1000 --seeds 0 1 2 --starts 1 \
        --steps 45 --score-every 2 --lr 0.05 --final-lr 0.005

Both tune the same five hyperparameters in the same box (``timeseries.tuning``'s
``suggest_reservoir``) on the same reservoir draws (``--seeds``; a setting scores the mean
over them) for the same score: log10 NRMSE84 of Mackey-Glass τ = 17 (3000 training
steps), or with ``--task narma10`` the log10 validation NRMSE of NARMA-10 (a one-step
readout fitted on 2800 rows after a washout of 200, scored on the next 2000), or with
``--task lorenz`` minus the mean valid time of Lorenz forecasts (``LorenzValidTime``: 5000
training steps, 10 closed-loop starts). TPE evaluates that score directly; the gradient
descends a differentiable stand-in (:func:`torch_esn.tune.forecast_loss`: 84-step closed
loops from ``--loss-starts`` starts after training, 400-step ones for Lorenz, or
``--horizon`` steps; with ``--stand-in blocks`` Mackey-Glass's NRMSE84 itself, 84-step
loops from the ends of the first ``--loss-starts`` of its 50 teacher-forced blocks scored
at the 84th step; for NARMA-10 :func:`torch_esn.tune.readout_loss`, the same validation
error per instance, averaged over the seeds as the NMSE rather than the log10 NRMSE), and
its settings are scored every ``--score-every`` steps (outside the timed descent).
``--mode refine`` lets a shorter TPE search propose and the gradient refine its best
``--refine`` trials (what :func:`torch_esn.tune.search_and_refine` does in one call; timed
here in its two parts, its best so far starting at the short search's best). Then the best
setting of each is scored at the unseen reservoir seeds ``--test-seeds`` on another stretch of
the attractor (for NARMA-10: on another draw of its input; for Lorenz: another trajectory, 30
starts).
"""

from __future__ import annotations

import argparse
import json
import time

import torch
from scipy.stats import qmc

from experiments.search_timeseries import (
    evaluate_lorenz,
    evaluate_mackey_glass,
    mackey_glass_series,
    objective_for,
)
from timeseries.evaluation import NRMSE84_FREE, NRMSE84_TEACHER
from timeseries.tasks import narma
from timeseries.tuning import MackeyGlassNRMSE84, NarmaNRMSE, suggest_reservoir
from torch_esn import Reservoir
from torch_esn.search import batched_search
from torch_esn.tune import TUNABLE, Hyperparameters, descend, forecast_loss, readout_loss

# the box of suggest_reservoir's defaults
BOUNDS = dict(
    spectral_radius=(0.5, 1.3),
    leak_rate=(0.1, 1.0),
    input_scale=(0.05, 2.0),
    input_bias=(0.0, 2.0),
    ridge=(1e-12, 1e-3),
)
DEFAULT_START = dict(
    spectral_radius=0.9, leak_rate=0.5, input_scale=0.5, input_bias=0.2, ridge=1e-8
)
ANOTHER_STRETCH = 20_500  # transient of the test series: 20k samples after the search's
NARMA_STEPS, NARMA_TRAIN, NARMA_WASHOUT = 5000, 3000, 200
NARMA_SEARCH_DRAW, NARMA_TEST_DRAW = 0, 1  # the input's seeds: searched on, tested on
LORENZ_HORIZON = 400  # the stand-in's closed loops: about 3.6 Lyapunov times


def task_objective(task: str, size: int, seeds):
    """The score both searches minimise, on the reservoir draws ``seeds``."""
    if task == "narma10":
        return narma_objective(size, seeds, NARMA_SEARCH_DRAW)
    if task == "lorenz":
        return objective_for("lorenz", size, tuple(seeds), squares=False)
    return MackeyGlassNRMSE84(size=size, seeds=tuple(seeds), series=mackey_glass_series())


def read_run(path: str):
    """What ``--json`` wrote to ``path``, and the objective it searched rebuilt from its
    config (task, size and search seeds)."""
    with open(path) as f:
        run = json.load(f)
    config = run["config"]
    return run, task_objective(config["task"], config["size"], config["seeds"])


def narma_objective(size: int, seeds, draw: int) -> NarmaNRMSE:
    u, y = narma(NARMA_STEPS + 1, 10, seed=draw)
    return NarmaNRMSE(
        size=size,
        seeds=tuple(seeds),
        inputs=u[:, :-1],  # the state after u(t) reads y(t + 1)
        targets=y[:, 1:],
        train=NARMA_TRAIN,
        washout=NARMA_WASHOUT,
    )


def closed_loop_stand_in(objective, series: torch.Tensor, **loops):
    """:func:`torch_esn.tune.forecast_loss` on ``series`` (T, F) with the objective's training
    steps and washout, and the closed loops ``loops`` describes."""

    def loss(reservoir, h):
        return forecast_loss(
            reservoir, h, series, train=objective.train, washout=objective.washout, **loops
        )

    return loss


def forecast_stand_in(objective, loss_starts, horizon=NRMSE84_FREE):
    """Closed loops of ``horizon`` steps (NRMSE84's 84 by default; the experiment's Lorenz
    default is :data:`LORENZ_HORIZON`) from ``loss_starts`` starts in the 2000 steps after the
    objective's fit (its training steps and washout)."""
    s = objective.series[0, : objective.train + 2000]
    return closed_loop_stand_in(objective, s, starts=loss_starts, horizon=horizon)


def block_stand_in(objective: MackeyGlassNRMSE84, blocks: int):
    """Mackey-Glass: the objective's own NRMSE84 made differentiable — closed loops of 84
    steps from the ends of its first ``blocks`` teacher-forced blocks (the states of one
    teacher-forced run through them, not each block's own from zero), scored at the 84th
    step only."""
    teacher, free = NRMSE84_TEACHER, NRMSE84_FREE  # nrmse84's blocks
    blocks = min(blocks, objective.blocks)
    length = objective.train + 1 + (blocks - 1) * objective.stride + teacher + free
    at = objective.train + teacher + objective.stride * torch.arange(blocks)
    s = objective.series[0, :length]
    return closed_loop_stand_in(objective, s, at=at, horizon=free, score="last")


def readout_stand_in(objective: NarmaNRMSE):
    """NARMA-10: the objective's own validation error per instance, differentiable."""
    u, y, T = objective.inputs[0], objective.targets[0], objective.train

    def loss(reservoir, h):
        return readout_loss(reservoir, h, (u[:T], y[:T]), (u[T:], y[T:]), washout=objective.washout)

    return loss


def starts(count: int, seed: int) -> list[dict]:
    """The default start, then count − 1 scrambled-Sobol points of the box (log scale for
    the input scale and ridge)."""
    size = 1 << max(0, count - 2).bit_length()  # Sobol points come in powers of two
    points = qmc.Sobol(len(TUNABLE), seed=seed).random(size)
    settings = [dict(DEFAULT_START)]
    for row in points[: count - 1]:
        setting = {}
        for value, name in zip(row, TUNABLE, strict=True):
            low, high = BOUNDS[name]
            if name in ("input_scale", "ridge"):
                setting[name] = float(low * (high / low) ** value)
            else:
                setting[name] = float(low + (high - low) * value)
        settings.append(setting)
    return settings


def gradient(
    hyper, stand_in, size, seeds, score, score_every, steps, lr, final_lr=None, input_size=1
):
    """Descend from ``hyper``; returns the timed curve [(seconds, best score)] and the best
    setting found (by ``score``)."""
    E = hyper.instances
    reservoir = Reservoir(
        input_size,
        size,
        input_bias=1.0,
        density=min(1.0, 10 / size),
        instances=E * len(seeds),
        seed=[s for _ in range(E) for s in seeds],  # setting e on every search seed
        dtype=torch.float64,
    )
    curve, best = [], (float("inf"), None)
    timed = [0.0]
    last = [time.perf_counter()]

    def checkpoint(step, losses, h):
        nonlocal best
        timed[0] += time.perf_counter() - last[0]
        if step % score_every == score_every - 1 or step == steps - 1:
            settings = h.settings()
            values = score(settings)
            for value, setting in zip(values, settings, strict=True):
                if value < best[0]:
                    best = (value, setting)
            curve.append((timed[0], best[0]))
            print(f"  gradient step {step + 1}: {timed[0]:.0f} s, best score {best[0]:.3f}")
        last[0] = time.perf_counter()

    def loss(h):
        return stand_in(reservoir, h)

    descend(loss, hyper, steps=steps, lr=lr, final_lr=final_lr, callback=checkpoint)
    return curve, best


def tpe(objective, trials, batch, seed):
    curve, start = [], time.perf_counter()

    def timed(params, report):
        values = objective(params, report)
        best = min([curve[-1][1] if curve else float("inf"), *(v for v in values if v == v)])
        curve.append((time.perf_counter() - start, best))
        return values

    study = batched_search(timed, suggest_reservoir, trials=trials, batch=batch, seed=seed)
    return study, curve


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--task", choices=["mackey-glass", "narma10", "lorenz"], default="mackey-glass"
    )
    parser.add_argument("--size", type=int, default=200)
    parser.add_argument("--mode", choices=["gradient", "refine"], default="gradient")
    parser.add_argument("--trials", type=int, default=200, help="TPE trials")
    parser.add_argument("--batch", type=int, default=10)
    parser.add_argument("--starts", type=int, default=4, help="gradient: starts descended at once")
    parser.add_argument("--refine", type=int, default=8, help="refine: TPE's best, refined")
    parser.add_argument("--refine-trials", type=int, default=50, help="refine: its TPE trials")
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--lr", type=float, default=0.02, help="step, fraction of the box")
    parser.add_argument("--final-lr", type=float, default=None, help="cosine-decayed to this")
    parser.add_argument("--loss-starts", type=int, default=20, help="closed loops per loss")
    parser.add_argument(
        "--horizon",
        type=int,
        default=None,
        help="window stand-in and Lorenz: steps of each closed loop (default 84; Lorenz "
        f"{LORENZ_HORIZON})",
    )
    parser.add_argument(
        "--stand-in",
        choices=["window", "blocks"],
        default="window",
        help="Mackey-Glass: loops from --loss-starts starts after training, scored at every "
        "step (window), or from the objective's own blocks, scored at step 84 (blocks)",
    )
    parser.add_argument("--score-every", type=int, default=10)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0], help="search seeds")
    parser.add_argument("--test-seeds", type=int, nargs="+", default=list(range(100, 110)))
    parser.add_argument("--seed", type=int, default=0, help="TPE sampler and Sobol starts")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    if args.horizon is not None and args.horizon < 1:
        parser.error(f"--horizon must be a positive number of steps, got {args.horizon}")
    if args.horizon is not None and (
        args.task == "narma10" or (args.task == "mackey-glass" and args.stand_in == "blocks")
    ):
        parser.error(
            "--horizon sets the window stand-in's and Lorenz's loops, not NARMA-10's "
            "readout or the blocks' 84 steps"
        )
    torch.set_num_threads(1)

    objective = task_objective(args.task, args.size, args.seeds)
    horizon = args.horizon
    if horizon is None:
        horizon = LORENZ_HORIZON if args.task == "lorenz" else NRMSE84_FREE
    if args.task == "narma10":
        stand_in = readout_stand_in(objective)
    elif args.task == "lorenz":
        stand_in = forecast_stand_in(objective, args.loss_starts, horizon)
    elif args.stand_in == "blocks":
        stand_in = block_stand_in(objective, args.loss_starts)
    else:
        stand_in = forecast_stand_in(objective, args.loss_starts, horizon)
    score_name = {"narma10": "log10 NRMSE", "lorenz": "minus valid time"}.get(
        args.task, "log10 NRMSE84"
    )

    def score(settings):
        with torch.no_grad():
            return objective(settings)

    print(f"TPE, {args.trials} trials in batches of {args.batch}:")
    study, tpe_curve = tpe(objective, args.trials, args.batch, args.seed)
    tpe_seconds, tpe_best = tpe_curve[-1]
    print(f"  {tpe_seconds:.0f} s, best {score_name} {tpe_best:.3f}")

    if args.mode == "gradient":
        hyper = Hyperparameters.from_settings(starts(args.starts, args.seed), bounds=BOUNDS)
        search_seconds = 0.0
    else:
        print(f"refine: TPE, {args.refine_trials} trials, then its best {args.refine}:")
        t0 = time.perf_counter()
        short = batched_search(
            objective,
            suggest_reservoir,
            trials=args.refine_trials,
            batch=args.batch,
            seed=args.seed + 1,
        )
        search_seconds = time.perf_counter() - t0
        ranked = sorted((t for t in short.trials if t.value is not None), key=lambda t: t.value)
        hyper = Hyperparameters.from_settings(
            [t.params for t in ranked[: args.refine]], bounds=BOUNDS
        )
        print(f"  {search_seconds:.0f} s, best {ranked[0].value:.3f}")
    print(f"gradient, {hyper.instances} instances, {args.steps} steps:")
    curve, (grad_best, grad_setting) = gradient(
        hyper,
        stand_in,
        args.size,
        args.seeds,
        score,
        args.score_every,
        args.steps,
        args.lr,
        args.final_lr,
        input_size=3 if args.task == "lorenz" else 1,
    )
    curve = [(search_seconds + t, v) for t, v in curve]
    if args.mode == "refine":  # the hybrid's best so far includes its own TPE's
        start_value, start_setting = ranked[0].value, ranked[0].params
        curve = [(search_seconds, start_value)] + [(t, min(v, start_value)) for t, v in curve]
        if start_value < grad_best:
            grad_best, grad_setting = start_value, start_setting
    reached = next((t for t, v in curve if v <= tpe_best), None)
    when = "never" if reached is None else f"after {reached:.0f} s ({reached / tpe_seconds:.2f}×)"
    print(f"gradient reaches TPE's best {tpe_best:.3f}: {when}; its best {grad_best:.3f}")

    tests = {}
    for name, setting in (("tpe", study.best_trial.params), ("gradient", grad_setting)):
        if args.task == "lorenz":
            times = evaluate_lorenz(setting, args.size, args.test_seeds, squares=False)
            times = times["against_rk4"]
            tests[name] = dict(setting=setting, valid_time=times)
            print(
                f"{name:>8} at unseen seeds: valid time median {times['median']:.2f}, mean "
                f"{times['mean']:.2f}, 10th percentile {times['p10']:.2f} Lyapunov times"
            )
            continue
        if args.task == "narma10":
            test = narma_objective(args.size, args.test_seeds, NARMA_TEST_DRAW)
            with torch.no_grad():
                errors = test.nrmse([setting])
        else:
            errors = evaluate_mackey_glass(setting, args.size, args.test_seeds, ANOTHER_STRETCH)
        tests[name] = dict(setting=setting, nrmse=errors.tolist())
        print(
            f"{name:>8} at unseen seeds: NRMSE median {errors.median():.2e}, mean "
            f"{errors.mean():.2e}, worst {errors.max():.2e}"
        )
    out = dict(
        config=vars(args),
        tpe=dict(seconds=tpe_seconds, best=tpe_best, curve=tpe_curve),
        gradient=dict(best=grad_best, curve=curve, reached_tpe_best_after=reached),
        test=tests,
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
