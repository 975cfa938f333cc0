"""Greedy readout selection (rl.trainers.selection): a refit is kept only if its greedy
episode is no longer than the readout it replaced."""

import copy

import pytest
import torch

from rl.analysis import greedy_episodes
from rl.critics import ESNCritic, MixtureCritic, VotingCritic
from rl.envs import Acrobot
from rl.schedules import PiecewiseConstant
from rl.trainers import Exploration, FiniteHorizonTrainer
from rl.trainers.selection import ReadoutSelection


def test_the_selection_states_by_hand():
    """Three trials of two instances each (a population's members go together)."""
    sel = ReadoutSelection(3, instances=2)
    c0 = torch.arange(6.0).view(6, 1, 1)
    sel.before_fit(c0)  # nothing kept yet: every length unknown
    sel.after_fit(torch.tensor([0, 5, 0]))  # trials 0 and 2 are between episodes
    # trial 0's proposal reaches the goal in 10 (accepted: nothing to compare with); trial 1's
    # episode was partly the old readout's (its proposal goes on trial next); trial 2 runs on
    reject = sel.episode_ends(
        torch.tensor([True, True, False]),
        torch.tensor([True, True, False]),
        torch.tensor([10, 7, 3]),
    )
    assert not reject.any()
    assert sel.kept_length.tolist() == [10, 0, 0]
    reject = sel.episode_ends(
        torch.tensor([False, True, True]),
        torch.tensor([False, True, True]),
        torch.tensor([1, 9, 8]),
    )
    assert not reject.any() and sel.kept_length.tolist() == [10, 9, 8]
    assert sel.accepted.tolist() == [1, 1, 1]

    c1 = c0 + 100  # the readouts in use now are the kept ones: set aside at the next refit
    sel.before_fit(c1)
    assert torch.equal(sel.kept, c1)
    sel.after_fit(torch.tensor([0, 0, 4]))
    c2 = c0 + 200  # the proposals
    # trial 0's proposal ties (kept), trial 1's takes 12 > 9 (rejected at its end)
    reject = sel.episode_ends(
        torch.tensor([True, True, False]),
        torch.tensor([True, True, False]),
        torch.tensor([10, 12, 0]),
    )
    assert reject.tolist() == [False, True, False] and sel.kept_length.tolist() == [10, 9, 8]
    restored = sel.restore(c2, reject)
    assert torch.equal(restored[2:4], c1[2:4]) and torch.equal(
        restored[[0, 1, 4, 5]], c2[[0, 1, 4, 5]]
    )
    # trial 2's proposal went on trial at its episode's end (above); 8 steps without the
    # goal and it cannot be shorter than the kept 8: rejected at once, mid-episode
    sel.episode_ends(
        torch.tensor([False, False, True]),
        torch.tensor([False, False, True]),
        torch.tensor([0, 0, 6]),
    )
    assert sel.phase.tolist() == [0, 0, 2]
    assert not sel.overran(torch.tensor([50, 50, 7])).any()
    assert sel.overran(torch.tensor([50, 50, 8])).tolist() == [False, False, True]
    assert sel.rejected.tolist() == [0, 1, 1]

    # a proposal replaced by the next refit before it is judged: the kept readout stays
    sel.before_fit(c1)  # all idle: the kept readouts are set aside again
    sel.after_fit(torch.tensor([3, 3, 3]))
    sel.before_fit(c2)  # trial 0's proposal is still waiting: not set aside
    assert torch.equal(sel.kept, c1)
    # a random action spoils the episode it is taken in: the proposal on trial there
    # (trial 1's, after its episode's end) waits for the next whole episode
    ended = torch.tensor([False, True, False])
    sel.episode_ends(ended, ended, torch.tensor([0, 9, 0]))
    assert sel.phase.tolist() == [1, 2, 1]
    sel.explored(torch.tensor([False, True, False]))
    assert sel.phase.tolist() == [1, 1, 1] and sel.whole.tolist() == [False, False, False]
    sel.episode_ends(ended, ended, torch.tensor([0, 95, 0]))  # spoilt: judges nothing
    assert sel.kept_length.tolist() == [10, 9, 8] and sel.phase.tolist() == [1, 2, 1]
    assert sel.whole.tolist() == [False, True, False]
    state = copy.deepcopy(sel.state_dict())
    sel.forget()
    assert sel.kept_length.tolist() == [0, 0, 0] and sel.phase.tolist() == [0, 0, 0]
    sel.load_state_dict(state)
    assert sel.kept_length.tolist() == [10, 9, 8] and sel.phase.tolist() == [1, 2, 1]

    # with nothing kept, a whole episode of the readout in use measures it: not the
    # episodes under way when the selection forgot (the goal moved during them)
    sel.forget()
    every = torch.tensor([True, True, True])
    sel.episode_ends(every, every, torch.tensor([20, 30, 40]))
    assert sel.kept_length.tolist() == [0, 0, 0]
    sel.episode_ends(every, torch.tensor([True, False, True]), torch.tensor([21, 400, 41]))
    assert sel.kept_length.tolist() == [21, 0, 41]


def _critic(instances: int, seed):
    return ESNCritic(
        instances,
        40,
        observation_size=2,
        density=0.2,
        input_scale=0.07,
        spectral_radius=0.5,
        episode_start="rest",
        seed=seed,
    )


def _trainer(select: bool, schedule, seed: int = 3, trials: int = 4, critic=None):
    """Acrobot trials to a low goal (height 0.2): a small critic learns it in 5000 steps."""
    env = Acrobot(trials, height=0.2, max_steps=400, observe="angles", seed=seed)
    critic = _critic(trials, seed) if critic is None else critic
    return FiniteHorizonTrainer(
        env,
        critic,
        Exploration(schedule, hold=3),
        horizon=100,
        window=3000,
        window_shape="exponential",
        fit_every=500,
        ridge=1e-6,
        standardize=True,
        fit_random=True,
        select_readouts=select,
        seed=seed,
    )


GREEDY_LATE = PiecewiseConstant.switched_at([0.3, 0.0], [5000])
STEPS = 10_300  # mid-interval: the last refit's proposals are judged by then


@pytest.fixture(scope="module")
def selected_run():
    """The trainer after STEPS steps, its goal records, and every trial's kept length at
    each refit."""
    trainer = _trainer(True, GREEDY_LATE)
    history = []
    fit = trainer.fit

    def recording_fit(step=None):
        history.append(trainer.selection.kept_length.clone())
        fit(step)

    trainer.fit = recording_fit
    records = trainer.run(STEPS)
    return trainer, records, torch.stack(history)


def test_a_kept_readout_is_never_longer_and_is_what_a_greedy_episode_takes(selected_run):
    """Once measured, the kept episode length never grows, proposals are both kept and
    rejected, and the readout kept at the end takes exactly its kept length in a fresh
    greedy episode (rl.analysis.greedy_episodes, outside the trainer)."""
    trainer, _, history = selected_run
    sel = trainer.selection
    late = history
    known = late > 0
    assert int(known[-1].sum()) >= 2
    assert bool(((late[1:] <= late[:-1]) | ~known[:-1]).all())  # non-increasing once known
    assert bool((late[1:] < late[:-1]).any())  # and it did fall somewhere
    assert int(sel.accepted.sum()) > 4 and int(sel.rejected.sum()) > 0

    idle = (sel.phase == 0) & (sel.kept_length > 0)
    assert idle.any()
    env = Acrobot(4, height=0.2, max_steps=400, observe="angles", seed=3)
    lengths = greedy_episodes(copy.deepcopy(trainer.critic), env, 400).lengths
    assert torch.equal(lengths[idle], sel.kept_length[idle])


def test_a_selecting_trial_is_the_same_in_any_batch(selected_run):
    trainer, records, _ = selected_run
    b = int(trainer.selection.rejected.argmax())  # a trial whose selection did something
    alone = _trainer(True, GREEDY_LATE, seed=3 + b, trials=1)
    assert torch.equal(alone.run(STEPS)[:, 0], records[:, b])
    for name in ("kept_length", "accepted", "rejected"):
        assert getattr(alone.selection, name)[0] == getattr(trainer.selection, name)[b]


def test_a_selecting_population_of_identical_members_acts_as_one_of_them(selected_run):
    """Three copies of each trial's reservoir vote unanimously; their readouts are kept
    and restored together, so the agents are the single critics, selection and all."""
    trainer, records, _ = selected_run
    members = _critic(12, [s for s in (3, 4, 5, 6) for _ in range(3)])
    voting = _trainer(True, GREEDY_LATE, critic=VotingCritic(members, 3))
    assert torch.equal(voting.run(STEPS), records)
    assert torch.equal(voting.selection.rejected, trainer.selection.rejected)
    w = members.readout.weight.detach().view(4, 3, *members.readout.weight.shape[1:])
    for p in range(3):
        assert torch.equal(w[:, p], trainer.critic.readout.weight.detach())


def test_selection_changes_nothing_when_every_action_is_random():
    """ε = 1: no episode is whole, so no refit is judged or undone."""
    explore = PiecewiseConstant.switched_at([1.0], [])
    selecting = _trainer(True, explore)
    records = selecting.run(2000)
    assert torch.equal(records, _trainer(False, explore).run(2000))
    assert int(selecting.selection.accepted.sum() + selecting.selection.rejected.sum()) == 0
    assert int(records.sum()) > 0  # episodes did end at the goal


def test_a_checkpoint_keeps_the_selection(selected_run, tmp_path):
    whole, records, _ = selected_run
    half = _trainer(True, GREEDY_LATE)
    half.run(7000, checkpoint=tmp_path / "run.pt", checkpoint_every=7000)
    assert bool((half.selection.kept_length > 0).any())
    resumed = _trainer(True, GREEDY_LATE)
    resumed.load_checkpoint(tmp_path / "run.pt")
    assert torch.equal(resumed.run(STEPS), records)
    for name in ("kept_length", "accepted", "rejected", "phase"):
        assert torch.equal(getattr(resumed.selection, name), getattr(whole.selection, name))


def test_selection_refuses_a_mixture_critic_and_the_fit_vote():
    env = Acrobot(2, observe="angles")
    critic = MixtureCritic(2, 20, components=2, observation_size=2, density=0.3, seed=0)
    with pytest.raises(ValueError, match="select_readouts does not support a mixture"):
        FiniteHorizonTrainer(env, critic, Exploration(lambda s: 0.1), select_readouts=True)
    with pytest.raises(ValueError, match="select_readouts must be False, True or 'backoff'"):
        FiniteHorizonTrainer(
            env, _critic(2, 0), Exploration(lambda s: 0.1), select_readouts="sometimes"
        )
    voting = VotingCritic(_critic(4, 0), 2, rule="fit")
    with pytest.raises(ValueError, match="select_readouts does not support rule='fit'"):
        FiniteHorizonTrainer(env, voting, Exploration(lambda s: 0.1), select_readouts=True)


def test_the_backoff_lets_refits_pass_after_rejections_by_hand():
    """After k rejections in a row, 2^k − 1 refits pass unproposed (to be undone); a
    proposal kept with a shorter episode, or a move of the goal, restarts the count."""
    sel = ReadoutSelection(2, backoff=True)
    coefficients = torch.zeros(2, 3, 1)
    both = torch.tensor([True, True])

    def refit_and_judge(lengths):
        sel.before_fit(coefficients)
        passing = sel.after_fit(torch.tensor([0, 0]))
        sel.episode_ends(both, both, torch.tensor(lengths))
        return passing.tolist()

    assert refit_and_judge([10, 10]) == [False, False]  # measured: 10 each
    proposed = []
    for _ in range(8):  # trial 0's proposals all take 12; trial 1's all 10 (ties: kept)
        passing = refit_and_judge([12, 10])
        proposed.append(not passing[0])
        assert not passing[1]
    # rejected at refit 0 (1 passes), 2 (3 pass), 6 (7 pass)
    assert proposed == [True, False, True, False, False, False, True, False]
    assert sel.streak.tolist() == [3, 0] and sel.rejected.tolist() == [3, 0]
    sel.wait[0] = 0  # (as if the seven had passed) a shorter proposal restarts the count
    assert refit_and_judge([9, 10]) == [False, False]
    assert sel.streak.tolist() == [0, 0] and sel.kept_length.tolist() == [9, 10]
    sel.streak[0], sel.wait[0] = 2, 3
    sel.forget()
    assert sel.streak.tolist() == [0, 0] and sel.wait.tolist() == [0, 0]

    plain = ReadoutSelection(1)  # without backoff every refit is proposed
    plain.before_fit(coefficients[:1])
    plain.after_fit(torch.tensor([0]))
    plain.episode_ends(both[:1], both[:1], torch.tensor([10]))
    for _ in range(3):
        plain.before_fit(coefficients[:1])
        assert not plain.after_fit(torch.tensor([0])).any()
        plain.episode_ends(both[:1], both[:1], torch.tensor([12]))
    assert plain.rejected.tolist() == [3]
