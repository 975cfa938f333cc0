"""Callbacks while training: what they are given, that they change nothing, and the
plain-text progress report."""

import io

import pytest
import torch

from rl.critics import TableCritic
from rl.envs import MountainCar
from rl.trainers import Exploration, ProgressPrinter, SarsaTrainer


def trainer(seed=3):
    return SarsaTrainer(
        MountainCar(3, seed=seed, observe="full"), TableCritic(3), Exploration(lambda s: 0.1)
    )


def test_a_callback_sees_every_record_and_changes_nothing():
    seen = []
    watched = trainer()
    watched.add_callback(lambda step, record: seen.append((step, record.clone())))
    records = watched.run(3000)
    assert [s for s, _ in seen] == [1000, 2000, 3000]
    assert torch.equal(torch.stack([r for _, r in seen]), records)  # (3, B) goal records
    assert torch.equal(trainer().run(3000), records)


def test_the_progress_printer_reports_steps_goals_and_time_left():
    out = io.StringIO()
    watched = trainer()
    watched.add_callback(ProgressPrinter(4000, every=2000, stream=out, label="table"))
    records = watched.run(4000)
    lines = out.getvalue().splitlines()
    assert [line.split(":")[0] for line in lines] == ["table", "table"]
    assert "step    2000 / 4000 ( 50 %)" in lines[0] and "step    4000 / 4000 (100 %)" in lines[1]
    assert f"{float(records[-1].double().mean()):.2f} goals per 1000 steps" in lines[1]
    assert lines[1].endswith("~0 s left")
    with pytest.raises(ValueError, match="every must be a positive integer"):
        ProgressPrinter(10, every=0)
