import pytest
import torch
from torch import nn

from rl.critics import ESNCritic, VotingCritic
from rl.envs import MountainCar
from rl.trainers import Exploration, SarsaTrainer

from .problems import near_goal_trainer


class FixedQ(nn.Module):
    """Members whose Q values are given: (B·P, C)."""

    def __init__(self, q):
        super().__init__()
        self.q, self.num_actions, self.num_features = q, q.shape[1], 2
        self.readout = nn.Module()
        self.readout.instances = len(q)

    def q_values(self, obs):
        assert obs.shape[0] == len(self.q)
        return self.q

    def commit(self, action):
        return torch.stack([action.double(), -action.double()], -1)


def test_the_majority_vote_by_hand():
    q = torch.tensor(
        [
            # agent 0: votes for 2, 2, 0 → action 2 (the mean Q would pick 0)
            [0.0, 1.0, 3.0],
            [0.0, 1.0, 2.0],
            [9.0, 1.0, 2.0],
            # agent 1: votes 0, 1, 2 (a three-way tie): the largest summed Q, action 1
            [1.0, 0.0, 0.0],
            [0.0, 4.0, 0.0],
            [0.0, 0.0, 1.0],
        ],
        dtype=torch.float64,
    )
    critic = VotingCritic(FixedQ(q), 3)
    scores = critic.q_values(torch.zeros(2, 1))
    assert scores.argmax(-1).tolist() == [2, 1]
    assert scores.floor().tolist() == [[1.0, 0.0, 2.0], [1.0, 1.0, 1.0]]  # vote counts
    assert VotingCritic(FixedQ(q), 3, rule="mean").q_values(torch.zeros(2, 1)).argmax(
        -1
    ).tolist() == [0, 1]
    memory = critic.commit(torch.tensor([2, 1]))
    assert memory.shape == (2, 3, 2) and memory[:, :, 0].tolist() == [[2, 2, 2], [1, 1, 1]]


def run(critic, trials, seed):
    return near_goal_trainer(critic, trials, seed).run(6000)


def test_a_population_of_identical_members_acts_as_one_of_them():
    """Three copies of one reservoir vote unanimously: the agent is that critic, and every
    member's readout is the one critic's fit on the agent's trajectory."""
    alone = ESNCritic(2, 30, density=0.2, seed=[7, 8])
    records = run(alone, 2, 4)
    members = ESNCritic(6, 30, density=0.2, seed=[7, 7, 7, 8, 8, 8])
    voted = run(VotingCritic(members, 3), 2, 4)
    assert torch.equal(voted, records) and int(records.sum()) > 0
    w = members.readout.weight.detach().view(2, 3, *members.readout.weight.shape[1:])
    for p in range(3):
        assert torch.equal(w[:, p], alone.readout.weight.detach())


def test_a_population_of_different_members_learns_and_differs_from_each():
    members = ESNCritic(6, 30, density=0.2, seed=0)
    records = run(VotingCritic(members, 3), 2, 0)
    w = members.readout.weight.detach()
    assert not torch.equal(w[0], w[1])  # each member fitted on its own features
    assert records.shape == (6, 2)


def test_td_training_and_bad_populations_are_refused():
    members = ESNCritic(6, 30, density=0.2, seed=0)
    with pytest.raises(ValueError, match="not a multiple of population 4"):
        VotingCritic(members, 4)
    with pytest.raises(ValueError, match="rule must be one of"):
        VotingCritic(members, 3, rule="median")
    trainer = SarsaTrainer(MountainCar(2), VotingCritic(members, 3), Exploration(lambda s: 0.0))
    with pytest.raises(TypeError, match="train it with FiniteHorizonTrainer"):
        trainer.run(3)


def test_batched_agents_equal_single_agent_runs():
    """Agent b of a batch of 3 (members seeded 3b … 3b + 2, streams seed + b) is the
    one-agent run with the same members and seed."""
    batched = run(VotingCritic(ESNCritic(9, 30, density=0.2, seed=0), 3), 3, 5)
    for b in range(3):
        members = ESNCritic(3, 30, density=0.2, seed=[3 * b, 3 * b + 1, 3 * b + 2])
        single = run(VotingCritic(members, 3), 1, 5 + b)
        assert torch.equal(single[:, 0], batched[:, b])
    assert int(batched.sum()) > 0
