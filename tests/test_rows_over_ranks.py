"""A harness row's trials split over the ranks of a gloo process group give the per-trial
records of the row run whole in one process."""

import json
import os

import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from experiments.rows import Row, run_row, run_row_over_ranks

ROW = Row("modified-mountain-car", "esn-lr", 3, 5, {}, 0.02)
KEYS = ("trials", "ept", "records", "mean", "best_tenth", "best", "best_episode")
MOUNTAIN_CAR_ROW = ("esn-lr", 2, 1, ())  # two trials of the 31k-step schedule
MOUNTAIN_CAR_KEYS = ("trials", "final_five_ept", "records", "mean", "std", "max")


def over_ranks(harness: str, out: str):
    """The merged row of ``harness`` ("chapter6" or "mountain-car") and the keys to compare."""
    if harness == "chapter6":
        return run_row_over_ranks(ROW, threads=1), (*KEYS, "shards")
    from experiments.mountain_car import run_row_over_ranks as mountain_car_over_ranks

    merged = mountain_car_over_ranks(MOUNTAIN_CAR_ROW, 7, os.path.join(out, "logs"), 1)
    return merged, (*MOUNTAIN_CAR_KEYS, "shares")


def worker(rank, world, init, out, harness="chapter6"):
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=init, rank=rank, world_size=world)
    try:
        merged, keys = over_ranks(harness, out)
        with open(os.path.join(out, f"{harness}-rank{rank}.json"), "w") as f:
            json.dump({key: merged[key] for key in keys}, f)
    finally:
        dist.destroy_process_group()


def test_trials_over_two_ranks_equal_one_process(tmp_path):
    init = f"file://{tmp_path / 'rendezvous'}"
    mp.spawn(worker, args=(2, init, str(tmp_path)), nprocs=2, join=True)
    ranks = [json.loads((tmp_path / f"chapter6-rank{r}.json").read_text()) for r in range(2)]
    torch.set_num_threads(1)
    whole = run_row(ROW, threads=1)
    assert ranks[0] == ranks[1]  # every rank holds the merged row
    assert ranks[0]["shards"] == 2
    for key in KEYS:
        assert ranks[0][key] == whole[key], key


def test_without_a_process_group_the_error_says_what_is_missing():
    import pytest

    with pytest.raises(RuntimeError, match="needs an initialised process group"):
        run_row_over_ranks(ROW)


def test_mountain_car_trials_over_two_ranks_equal_one_process(tmp_path):
    from experiments.mountain_car import run_row as mountain_car_row

    init = f"file://{tmp_path / 'rendezvous'}"
    mp.spawn(worker, args=(2, init, str(tmp_path), "mountain-car"), nprocs=2, join=True)
    ranks = [json.loads((tmp_path / f"mountain-car-rank{r}.json").read_text()) for r in range(2)]
    torch.set_num_threads(1)
    whole = mountain_car_row(*MOUNTAIN_CAR_ROW, 7, str(tmp_path / "whole"), 1)
    assert ranks[0] == ranks[1]  # every rank holds the merged row
    assert ranks[0]["shares"] == 2
    for key in MOUNTAIN_CAR_KEYS:
        assert ranks[0][key] == whole[key], key
