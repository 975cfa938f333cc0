"""The critic protocols: which critic implements which, and what a trainer refuses."""

import pytest
import torch

from rl.critics import (
    Critic,
    EchoStateCritic,
    ESNCritic,
    FNNCritic,
    FullStateCritic,
    GatedCritic,
    LinearReadoutCritic,
    MixtureCritic,
    SparseTDCritic,
    StatisticsLayout,
    TableCritic,
    TDCritic,
    TileCoder,
    TileCodingCritic,
    VotingCritic,
    require,
)
from rl.envs import MountainCar
from rl.trainers import Exploration, FiniteHorizonTrainer, LSTDTrainer, SarsaTrainer

PROTOCOLS = (
    Critic,
    TDCritic,
    SparseTDCritic,
    LinearReadoutCritic,
    GatedCritic,
    FullStateCritic,
    EchoStateCritic,
)


def critics():
    esn = dict(hidden_size=20, density=0.2, seed=0)
    return {
        "table": (TableCritic(2), {Critic, TDCritic, SparseTDCritic, FullStateCritic}),
        "tiles": (
            TileCodingCritic(2, TileCoder.sutton_acrobot()),
            {Critic, TDCritic, SparseTDCritic},
        ),
        "fnn": (FNNCritic(2, 5, observation_size=2), {Critic, TDCritic, FullStateCritic}),
        "esn": (
            ESNCritic(2, **esn),
            {Critic, TDCritic, LinearReadoutCritic, EchoStateCritic},
        ),
        "mixture": (
            MixtureCritic(2, components=2, **esn),
            {Critic, LinearReadoutCritic, GatedCritic, EchoStateCritic},
        ),
        "voting": (VotingCritic(ESNCritic(4, **esn), 2), {Critic, LinearReadoutCritic}),
    }


@pytest.mark.parametrize("name", list(critics()))
def test_each_critic_implements_exactly_its_protocols(name):
    critic, implements = critics()[name]
    for protocol in PROTOCOLS:
        assert isinstance(critic, protocol) == (protocol in implements), protocol.__name__


def test_statistics_layouts_say_how_instances_map_to_trials():
    critic_of = {name: critic for name, (critic, _) in critics().items()}
    assert critic_of["esn"].statistics_layout == StatisticsLayout()
    assert critic_of["mixture"].statistics_layout == StatisticsLayout(components=2)
    assert critic_of["voting"].statistics_layout == StatisticsLayout(population=2)
    fit_vote = VotingCritic(ESNCritic(4, hidden_size=20, density=0.2), 2, rule="fit")
    assert fit_vote.statistics_layout == StatisticsLayout(population=2, fit_records=True)
    # instance counts agree with the layout: B · P · K readouts
    for name in ("esn", "mixture", "voting"):
        critic, layout = critic_of[name], critic_of[name].statistics_layout
        assert critic.readout.instances == 2 * layout.population * layout.components


def test_trainers_refuse_a_critic_without_their_protocol_when_built():
    env, explore = MountainCar(2, observe="position"), Exploration(lambda s: 0.1)
    mixture = MixtureCritic(2, 20, components=2, density=0.2, seed=0)
    with pytest.raises(TypeError, match=r"SarsaTrainer needs .*TDCritic, got MixtureCritic"):
        SarsaTrainer(env, mixture, explore)
    table = TableCritic(2)
    for trainer in (FiniteHorizonTrainer, LSTDTrainer):
        with pytest.raises(TypeError, match=r"needs .*LinearReadoutCritic, got TableCritic"):
            trainer(MountainCar(2), table, explore)


def test_a_users_critic_missing_a_method_is_told_which():
    class Incomplete(torch.nn.Module):
        num_actions = 3

        def q_values(self, obs):
            return obs.new_zeros(len(obs), 3)

        def commit(self, action):
            return action

    with pytest.raises(TypeError, match="it lacks reset"):
        SarsaTrainer(MountainCar(2), Incomplete(), Exploration(lambda s: 0.1))
    with pytest.raises(TypeError, match="it lacks reset"):
        require(Incomplete(), Critic, "this")


def test_a_users_linear_critic_trains_under_the_finite_horizon_trainer():
    """A critic written against the protocol alone (no library base class) is trained."""
    from torch_esn import Readout

    class Linear(torch.nn.Module):
        num_actions, num_features = 3, 4
        statistics_layout = StatisticsLayout()

        def __init__(self, trials):
            super().__init__()
            self.readout = Readout(4, 1, instances=trials, dtype=torch.float64)

        def q_values(self, obs):
            actions = torch.arange(3, dtype=obs.dtype) - 1
            self._z = torch.stack(
                torch.broadcast_tensors(
                    obs, actions.expand(len(obs), 3), obs * actions, torch.ones_like(obs)
                ),
                -1,
            )  # (B, C, 4)
            return torch.bmm(self._z, self.readout.weight.mT)[..., 0] + self.readout.bias

        def commit(self, action):
            return self._z[torch.arange(len(action)), action]

        def reset(self, mask=None, obs=None):
            pass

        def fit_readout(self, statistics, *, ridge=None, standardize=False):
            self.readout.fit_statistics(statistics, ridge=ridge, standardize=standardize)

    critic = Linear(2)
    trainer = FiniteHorizonTrainer(
        MountainCar(2, observe="position"),
        critic,
        Exploration(lambda s: 0.3),
        window=400,
        fit_every=200,
        ridge=1e-6,
    )
    trainer.run(400)
    assert bool(critic.readout.weight.abs().sum(-1).gt(0).all())  # every trial was fitted


def test_an_esn_critic_passes_its_reservoir_settings_to_the_reservoir():
    """The reservoir's settings live in torch_esn.Reservoir alone: a critic forwards them
    (the thesis's reservoir where unset) and names an argument it does not know."""
    from torch_esn import Reservoir

    critic = ESNCritic(2, 30, leak_rate=0.3, spectral_radius=0.5, seed=4)
    alone = Reservoir(
        2,  # the observation and the action's value
        30,
        leak_rate=0.3,
        spectral_radius=0.5,
        density=0.04,
        distribution="binary",
        input_scale=0.14,
        input_density=0.5,
        input_bias=0.2,
        instances=2,
        seed=4,
        dtype=torch.float64,
    )
    assert torch.equal(critic.reservoir.weight_hh.to_dense(), alone.weight_hh.to_dense())
    assert torch.equal(critic.reservoir.weight_ih, alone.weight_ih)
    assert critic.reservoir.leak_rate.tolist() == [0.3, 0.3]
    with pytest.raises(TypeError, match="unexpected argument 'radius'; its reservoir takes"):
        ESNCritic(2, 30, radius=0.5)
