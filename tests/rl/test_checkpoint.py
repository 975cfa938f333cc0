"""A trainer stopped mid-run and resumed from its checkpoint in a fresh process ends exactly
as an uninterrupted run does."""

import subprocess
import sys
from pathlib import Path

import pytest
import torch

from .checkpointing import EVERY, RESTARTS, STEPS, make

ROOT = Path(__file__).resolve().parents[2]


def script(*args):
    subprocess.run(
        [sys.executable, "-m", "tests.rl.checkpointing", *map(str, args)],
        cwd=ROOT,
        check=True,
        capture_output=True,
        text=True,
    )


@pytest.mark.parametrize("kind", ["esn-lr", "esn-lr-exponential", "fnn-mmcp", "table"])
def test_an_interrupted_run_resumed_in_a_fresh_process_ends_bit_identical(kind, tmp_path):
    checkpoint, out = tmp_path / "run.pt", tmp_path / "out.pt"
    interrupt_at = 3 * EVERY + 234  # after the third checkpoint, before the fourth
    script(kind, checkpoint, out, "--interrupt-at", interrupt_at)
    assert not out.exists()  # it was stopped
    state = torch.load(checkpoint, weights_only=True)  # plain tensors and numbers
    assert state["step"] == 3 * EVERY
    script(kind, checkpoint, out, "--resume")
    resumed = torch.load(out, weights_only=True)

    trainer, shaping = make(kind)
    records = trainer.run(STEPS, RESTARTS, shaping)
    assert records.sum() > 0  # goals were reached: there was something to get wrong
    assert torch.equal(resumed["records"], records)
    expected = trainer.critic.state_dict()
    assert resumed["critic"].keys() == expected.keys()
    for name, tensor in expected.items():
        assert torch.equal(resumed["critic"][name], tensor), name


def test_checkpoint_arguments_are_checked(tmp_path):
    trainer, _ = make("table")
    with pytest.raises(ValueError, match="together"):
        trainer.run(10, checkpoint=tmp_path / "x.pt")
    with pytest.raises(ValueError, match="checkpoint_every must be a positive integer"):
        trainer.run(10, checkpoint=tmp_path / "x.pt", checkpoint_every=0)
