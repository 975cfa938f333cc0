import pytest
import torch
from torch import nn

from rl.critics import ESNCritic, VotingCritic
from rl.envs import MountainCar
from rl.trainers import Exploration, SarsaTrainer
from torch_esn import RidgeStatistics

from .problems import near_goal_trainer


class FixedQ(nn.Module):
    """Members whose Q values are given: (B·P, C)."""

    def __init__(self, q):
        super().__init__()
        self.q, self.num_actions, self.num_features = q, q.shape[1], 2
        self.readout = nn.Module()
        self.readout.instances = len(q)
        self.readout.weight = torch.zeros(len(q), 1, 2, dtype=q.dtype)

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
    with pytest.raises(TypeError, match=r"SarsaTrainer needs a critic implementing .*TDCritic"):
        SarsaTrainer(MountainCar(2), VotingCritic(members, 3), Exploration(lambda s: 0.0))


def test_batched_agents_equal_single_agent_runs():
    """Agent b of a batch of 3 (members seeded 3b … 3b + 2, streams seed + b) is the
    one-agent run with the same members and seed."""
    batched = run(VotingCritic(ESNCritic(9, 30, density=0.2, seed=0), 3), 3, 5)
    for b in range(3):
        members = ESNCritic(3, 30, density=0.2, seed=[3 * b, 3 * b + 1, 3 * b + 2])
        single = run(VotingCritic(members, 3), 1, 5 + b)
        assert torch.equal(single[:, 0], batched[:, b])
    assert int(batched.sum()) > 0


def test_the_fit_rule_by_hand():
    """The majority of the best-fitting members: the two best of an agent's three (errors 1,
    2) vote 2 and 0, a tie their summed Q breaks for 2; the best alone decides alone; all
    three are the plain majority. Before any fit (all errors 0) every member votes."""
    q = torch.tensor(
        [[0.0, 1.0, 3.0], [4.0, 1.0, 2.0], [0.0, 4.0, 1.0]], dtype=torch.float64
    )  # one agent of three members: greedy actions 2, 0, 1
    fit = VotingCritic(FixedQ(q), 3, rule="fit", electors=2)
    obs = torch.zeros(1, 1)
    assert fit.voters().tolist() == [[True, True, True]]  # no fit yet: a three-way tie
    assert fit.q_values(obs).floor().tolist() == [[1.0, 1.0, 1.0]]
    fit.fit_error.copy_(torch.tensor([[1.0, 2.0, 3.0]]))
    assert fit.voters().tolist() == [[True, True, False]]
    scores = fit.q_values(obs)
    assert scores.floor().tolist() == [[1.0, 0.0, 1.0]] and int(scores.argmax()) == 2
    fit.fit_error.copy_(torch.tensor([[3.0, 1.0, 2.0]]))
    assert int(fit.q_values(obs).argmax()) == 1  # members 1 and 2 tie 0 / 1: Q sums 4 / 5
    best = VotingCritic(FixedQ(q), 3, rule="fit", electors=1)
    best.fit_error.copy_(torch.tensor([[2.0, 1.0, 3.0]]))
    assert int(best.q_values(obs).argmax()) == 0  # member 1 alone
    everyone = VotingCritic(FixedQ(q), 3, rule="fit", electors=3)
    everyone.fit_error.copy_(torch.tensor([[3.0, 2.0, 1.0]]))
    assert torch.equal(everyone.q_values(obs), VotingCritic(FixedQ(q), 3).q_values(obs))


def test_record_fit_is_each_members_mean_squared_error_on_its_rows():
    """The error kept per member is that of its fitted readout on the rows, computed here
    directly from the rows and the readout's predictions."""
    members = ESNCritic(4, 5, density=0.5, seed=0, observation_size=1)
    critic = VotingCritic(members, 2)
    generator = torch.Generator().manual_seed(0)
    z = torch.randn(4, 40, members.num_features, dtype=torch.float64, generator=generator)
    y = torch.randn(2, 40, 1, dtype=torch.float64, generator=generator).repeat_interleave(2, 0)
    statistics = RidgeStatistics.from_data(z, y, instances=4)
    members.readout.fit_statistics(statistics, ridge=1e-3)
    critic.record_fit(statistics)
    with torch.no_grad():
        c = members.readout.coefficients()
        predicted = z @ c[:, :-1] + c[:, -1:].mT
    expected = (y - predicted).square().mean((1, 2)).view(2, 2)
    torch.testing.assert_close(critic.fit_error, expected)
    assert critic.fit_error.min() > 0


def test_the_trainer_reports_every_fit_to_the_population():
    members = ESNCritic(6, 30, density=0.2, seed=0)
    critic = VotingCritic(members, 3, rule="fit", electors=1)
    run(critic, 2, 0)
    assert critic.fit_error.shape == (2, 3) and bool((critic.fit_error > 0).all())
    assert critic.voters().sum(1).tolist() == [1, 1]  # one elector each (no ties)


def test_bad_electors_are_refused():
    members = ESNCritic(6, 30, density=0.2, seed=0)
    with pytest.raises(ValueError, match="electors is for rule='fit'"):
        VotingCritic(members, 3, electors=2)
    with pytest.raises(ValueError, match=r"electors must be in 1 … 3 \(population\), got 4"):
        VotingCritic(members, 3, rule="fit", electors=4)
    with pytest.raises(ValueError, match="electors must be an integer"):
        VotingCritic(members, 3, rule="fit", electors=1.5)


def test_of_esn_critics_seeds_agent_b_as_the_one_agent_seeded_s_plus_b():
    many = VotingCritic.of_esn_critics(
        3, 2, seed=5, hidden_size=20, density=0.2, rule="fit", electors=1
    )
    one = VotingCritic.of_esn_critics(1, 2, seed=7, hidden_size=20, density=0.2)
    weights = many.members.reservoir.weight_hh.to_dense()
    assert torch.equal(weights[4:6], one.members.reservoir.weight_hh.to_dense())
    assert not torch.equal(weights[4], weights[5])  # two different members
    assert (many.rule, many.electors, many.num_agents) == ("fit", 1, 3)


def test_of_esn_critics_takes_one_seed_per_agent_and_per_member_settings():
    agents = VotingCritic.of_esn_critics(
        2, 2, seed=[7, 7], hidden_size=20, density=0.2, spectral_radius=[0.5, 0.6, 0.9, 0.95]
    )
    one = VotingCritic.of_esn_critics(1, 2, seed=7, hidden_size=20, density=0.2)
    basis = agents.members.reservoir.recurrent_basis.to_dense()
    assert torch.equal(basis[:2], one.members.reservoir.recurrent_basis.to_dense())
    assert torch.equal(basis[:2], basis[2:])  # both agents on seed 7's draws
    assert agents.members.reservoir.spectral_radius.tolist() == [0.5, 0.6, 0.9, 0.95]
    for bad in ([7], [7, True], 1.5, True):
        with pytest.raises(ValueError, match="seed must be an integer or one integer per agent"):
            VotingCritic.of_esn_critics(2, 2, seed=bad, hidden_size=20)


def test_member_settings_give_member_p_of_every_agent_entry_p():
    agents = VotingCritic.of_esn_critics(
        3,
        2,
        seed=4,
        hidden_size=20,
        density=0.2,
        spectral_radius=0.9,
        member_settings=dict(spectral_radius=(0.4, 0.8), leak_rate=[0.3, 0.6]),
    )
    reservoir = agents.members.reservoir
    radii = torch.linalg.eigvals(reservoir.weight_hh.to_dense()).abs().amax(-1)  # dense eig
    torch.testing.assert_close(radii, torch.tensor([0.4, 0.8] * 3, dtype=radii.dtype))
    assert reservoir.leak_rate.flatten().tolist() == [0.3, 0.6] * 3
    same = VotingCritic.of_esn_critics(1, 2, seed=5, hidden_size=20, density=0.2)
    basis = reservoir.recurrent_basis.to_dense()
    assert torch.equal(basis[2:4], same.members.reservoir.recurrent_basis.to_dense())
    with pytest.raises(
        ValueError, match=r"member_settings\['input_scale'\] must hold one value per member \(2\)"
    ):
        VotingCritic.of_esn_critics(1, 2, hidden_size=20, member_settings=dict(input_scale=[0.1]))
    with pytest.raises(ValueError, match="member_settings may set spectral_radius"):
        VotingCritic.of_esn_critics(1, 2, hidden_size=20, member_settings=dict(density=[0.1, 0.2]))


def test_state_dict_round_trip_keeps_the_fit_errors_and_older_states_still_load():
    source = VotingCritic.of_esn_critics(2, 3, seed=1, hidden_size=20, density=0.2, rule="fit")
    run(source, 2, 0)
    copy = VotingCritic.of_esn_critics(2, 3, seed=1, hidden_size=20, density=0.2, rule="fit")
    copy.load_state_dict(source.state_dict())
    assert torch.equal(copy.fit_error, source.fit_error) and bool((copy.fit_error > 0).all())
    older = {k: v for k, v in source.state_dict().items() if k != "fit_error"}
    copy.load_state_dict(older)  # a state saved before fit_error existed
    assert bool((copy.fit_error == 0).all())
    assert torch.equal(copy.members.readout.weight, source.members.readout.weight)
