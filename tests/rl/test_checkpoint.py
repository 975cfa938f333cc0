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


def same(a, b) -> bool:
    """Nested states equal value for value (tensors, numbers, lists, dicts, None)."""
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.shape == b.shape and torch.equal(a, b)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def test_a_refused_checkpoint_leaves_the_trainer_as_it_was(tmp_path):
    """A checkpoint of other settings (fit_every 300 into 200) or of another environment
    (Mountain Car into the Modified Mountain Car) is refused before the trainer changes."""
    import copy

    from rl.critics import TableCritic
    from rl.envs import ModifiedMountainCar, MountainCar
    from rl.schedules import PiecewiseConstant
    from rl.trainers import Exploration, FiniteHorizonTrainer, SarsaTrainer

    trainer, shaping = make("esn-lr")
    trainer.run(600, RESTARTS, shaping)
    trainer.save_checkpoint(tmp_path / "esn.pt")
    other, _ = make("esn-lr")
    other = FiniteHorizonTrainer(  # the same trainer, refitting every 200 steps
        other.env,
        other.critic,
        other.exploration,
        horizon=10,
        window=1000,
        fit_every=200,
        ridge=1e-3,
        seed=4,
    )
    other.run(400, RESTARTS, shaping)
    before = copy.deepcopy(other.state_dict())
    with pytest.raises(ValueError, match="the trainer is unchanged"):
        other.load_checkpoint(tmp_path / "esn.pt")
    assert same(other.state_dict(), before)

    greedy = Exploration(PiecewiseConstant((0.0,), ()))
    car = SarsaTrainer(MountainCar(2, seed=0, observe="full"), TableCritic(2), greedy)
    car.run(300)
    car.save_checkpoint(tmp_path / "car.pt")
    pendulum = SarsaTrainer(ModifiedMountainCar(2, seed=0, observe="full"), TableCritic(2), greedy)
    pendulum.run(200)
    before = copy.deepcopy(pendulum.state_dict())
    with pytest.raises(ValueError, match="does not fit this SarsaTrainer"):
        pendulum.load_checkpoint(tmp_path / "car.pt")
    assert same(pendulum.state_dict(), before)


def test_a_truncated_file_or_another_kind_of_file_is_named(tmp_path):
    trainer, shaping = make("table")
    trainer.run(300, RESTARTS, shaping)
    trainer.save_checkpoint(tmp_path / "run.pt")
    data = (tmp_path / "run.pt").read_bytes()
    (tmp_path / "cut.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match=r"cut\.pt is truncated or not a checkpoint"):
        trainer.load_checkpoint(tmp_path / "cut.pt")
    (tmp_path / "empty.pt").write_bytes(b"")
    with pytest.raises(ValueError, match=r"empty\.pt is truncated or not a checkpoint"):
        trainer.load_checkpoint(tmp_path / "empty.pt")
    torch.save({"weights": torch.zeros(2)}, tmp_path / "model.pt")
    with pytest.raises(ValueError, match=r"model\.pt is not a trainer checkpoint"):
        trainer.load_checkpoint(tmp_path / "model.pt")
