import pytest
import torch

from rl.critics import ESNCritic, FNNCritic, TableCritic, action_encoding


def test_tentative_q_of_the_chosen_action_equals_the_committed_readout():
    critic = ESNCritic(4, 30, density=0.2, seed=0)
    critic.readout.weight.data.normal_()
    obs = torch.randn(4, 1, dtype=torch.float64)
    q = critic.q_values(obs)
    action = torch.tensor([0, 1, 2, 1])
    z = critic.commit(action)
    torch.testing.assert_close(
        critic.readout(z)[:, 0], q[torch.arange(4), action], rtol=0, atol=1e-12
    )
    # and the committed state is the one the reservoir reaches with that action
    u = torch.cat([obs, critic.actions[action].view(4, 1)], -1)
    h = critic.reservoir.step(u, torch.zeros(4, 30, dtype=torch.float64))
    torch.testing.assert_close(critic.h, h, rtol=0, atol=1e-12)


def test_critic_sizes_match_the_thesis():
    assert ESNCritic(2, 100, seed=0).num_features == 206  # 2 (M + N), M = 3: (x, a, b)
    assert TableCritic(1).table[0].numel() == 2970  # 18 × 55 × 3


def test_fnn_td_step_equals_an_autograd_gradient_step():
    critic = FNNCritic(3, 5, seed=0)
    obs = torch.randn(3, 2, dtype=torch.float64)
    action = torch.tensor([0, 2, 1])
    target = torch.tensor([-3.0, -1.0, 0.5], dtype=torch.float64)
    params = {n: getattr(critic, n).clone().requires_grad_() for n in ("w1", "b1", "w2", "b2")}
    x = critic.inputs(obs, critic.actions[action].unsqueeze(1))[:, 0]
    hidden = torch.tanh(torch.einsum("bi,bih->bh", x, params["w1"]) + params["b1"])
    q = (hidden * params["w2"]).sum(-1) + params["b2"]
    (0.5 * (target - q).square()).sum().backward()
    mask = torch.tensor([True, True, False])
    critic.q_values(obs)
    critic.update(critic.commit(action), target, 1.0, mask)
    rates = {"w1": 0.05, "b1": 0.05, "w2": 0.001, "b2": 0.001}
    for name, p in params.items():
        expected = p.detach() - rates[name] * p.grad
        expected[2] = p.detach()[2]  # the masked-out trial is untouched
        torch.testing.assert_close(getattr(critic, name), expected, rtol=0, atol=1e-12)


def test_two_frame_fnn_sees_the_previous_position():
    critic = FNNCritic(2, 4, observation_size=1, frames=2, seed=1)
    first = torch.tensor([[0.1], [0.2]], dtype=torch.float64)
    second = torch.tensor([[0.3], [0.4]], dtype=torch.float64)
    critic.q_values(first)
    critic.commit(torch.tensor([1, 1]))  # acting on a frame makes it the previous one
    x = critic.inputs(second, critic.actions.expand(2, 3, 1))
    assert x[0, 0].tolist() == [0.3, 0.1, -1.0]
    critic.reset(torch.tensor([True, False]))
    assert critic.inputs(second, critic.actions.expand(2, 3, 1))[:, 0, 1].tolist() == [0.0, 0.2]


def test_esn_td_step_equals_an_autograd_gradient_step_of_the_readout():
    critic = ESNCritic(3, 10, density=0.3, seed=0)
    critic.readout.weight.data.normal_(0, 0.1)
    obs = torch.randn(3, 1, dtype=torch.float64)
    critic.q_values(obs)
    z = critic.commit(torch.tensor([0, 2, 1]))
    target = torch.tensor([-2.0, 0.0, -1.0], dtype=torch.float64)
    weight = critic.readout.weight.detach().clone().requires_grad_()
    bias = critic.readout.bias.detach().clone().requires_grad_()
    q = torch.einsum("bf,bf->b", z, weight[:, 0]) + bias[:, 0]
    (0.5 * (target - q).square()).sum().backward()
    mask = torch.tensor([True, False, True])
    error = critic.update(z, target, 0.01, mask)
    torch.testing.assert_close(error, (target - q).detach(), rtol=0, atol=1e-12)
    expected = weight.detach() - 0.01 * weight.grad * mask.view(3, 1, 1)
    torch.testing.assert_close(critic.readout.weight, expected, rtol=0, atol=1e-12)
    torch.testing.assert_close(
        critic.readout.bias, bias.detach() - 0.01 * bias.grad * mask.view(3, 1), rtol=0, atol=1e-12
    )


@pytest.mark.parametrize(
    "make", [lambda: ESNCritic(3, 10, density=0.5, seed=0), lambda: FNNCritic(3, frames=2)]
)
def test_critic_reset_zeroes_only_masked_trials_and_checks_the_mask(make):
    critic = make()
    obs = torch.full((3, 1 if isinstance(critic, ESNCritic) else 2), 0.3, dtype=torch.float64)
    critic.q_values(obs)
    critic.commit(torch.tensor([0, 1, 2]))
    state = critic.h if isinstance(critic, ESNCritic) else critic.previous
    before = state.clone()
    assert bool((before.abs().sum(-1) > 0).all())  # every trial has a state to lose
    critic.reset(torch.tensor([True, False, True]))
    assert bool((state[[0, 2]] == 0).all()) and torch.equal(state[1], before[1])
    with pytest.raises(ValueError, match=r"mask must be a bool tensor of shape \(3,\)"):
        critic.reset(torch.tensor([1, 0, 1]))
    with pytest.raises(ValueError, match=r"shape \(3,\), got torch.bool of shape \(2,\)"):
        critic.reset(torch.tensor([True, False]))


def test_rest_start_puts_the_echo_state_at_rest_under_the_first_observation():
    critic = ESNCritic(3, 20, density=0.2, episode_start="rest", seed=0)
    obs = torch.tensor([[-0.9], [0.1], [0.4]], dtype=torch.float64)
    critic.q_values(obs)
    critic.commit(torch.tensor([0, 1, 2]))
    before = critic.h.clone()
    critic.reset(torch.tensor([True, False, True]), obs)
    u = torch.cat([obs, torch.zeros_like(obs)], -1)  # the first position, action 0
    h = torch.zeros(3, 20, dtype=torch.float64)
    for _ in range(2000):
        h = critic.reservoir.step(u, h)
    assert (critic.h[[0, 2]] - h[[0, 2]]).abs().max() < 1e-3  # rest_iterations = 30
    assert torch.equal(critic.h[1], before[1])
    critic.rest_iterations = 200
    critic.reset(None, obs)
    torch.testing.assert_close(critic.h, h, rtol=0, atol=1e-10)
    with pytest.raises(ValueError, match=r"needs the first observations: obs of shape \(3, 1\)"):
        critic.reset(torch.tensor([True, False, True]))
    with pytest.raises(ValueError, match="episode_start must be one of"):
        ESNCritic(3, 20, episode_start="warm")
    with pytest.raises(ValueError, match="rest_iterations must be a non-negative int, got -1"):
        ESNCritic(3, 20, episode_start="rest", rest_iterations=-1)


def test_two_frame_rest_start_repeats_the_first_position():
    critic = FNNCritic(2, frames=2, observation_size=1, episode_start="rest")
    critic.q_values(torch.tensor([[0.2], [0.3]], dtype=torch.float64))
    critic.commit(torch.tensor([0, 2]))
    first = torch.tensor([[-0.5], [-0.7]], dtype=torch.float64)
    critic.reset(torch.tensor([True, False]), first)
    assert critic.previous.tolist() == [[-0.5], [0.3]]  # x_{t−1} = x_t: at rest


def test_tabulated_rest_states_interpolate_the_exact_ones():
    exact = ESNCritic(4, 30, density=0.2, episode_start="rest", seed=3)
    table = ESNCritic(4, 30, density=0.2, episode_start="rest", rest_grid=(-1.2, 0.5, 171), seed=3)
    g = torch.Generator().manual_seed(0)
    inside = torch.rand(4, 1, generator=g, dtype=torch.float64) * 1.7 - 1.2
    for obs, atol in ((inside, 1e-4), (inside + 2.0, 1e-12)):  # outside: solved exactly
        exact.reset(None, obs)
        table.reset(None, obs)
        torch.testing.assert_close(table.h, exact.h, rtol=0, atol=atol)
    with torch.no_grad():  # a changed reservoir rebuilds the table
        for critic in (exact, table):
            critic.reservoir.spectral_radius.mul_(0.5)
    exact.reset(None, inside)
    table.reset(None, inside)
    torch.testing.assert_close(table.h, exact.h, rtol=0, atol=1e-4)
    with pytest.raises(ValueError, match=r"rest_grid must be \(low, high, points\)"):
        ESNCritic(2, 10, rest_grid=(0.5, -1.2, 10))
    with pytest.raises(ValueError, match="rest_grid needs a one-dimensional observation"):
        ESNCritic(2, 10, observation_size=2, rest_grid=(-1.0, 1.0, 10))


def test_action_encodings():
    assert action_encoding((-1.0, 0.0, 1.0)).tolist() == [[-1.0], [0.0], [1.0]]  # values
    assert torch.equal(action_encoding(4), torch.eye(4, dtype=torch.float64))  # one-hot
    with pytest.raises(ValueError, match="at least 2"):
        action_encoding(1)
    with pytest.raises(ValueError, match="sequence of action values"):
        action_encoding("left")


@pytest.mark.parametrize("actions", [(-1.0, 1.0), 5])
@pytest.mark.parametrize("observation_size", [1, 2, 4])
def test_esn_critic_reads_each_candidate_from_its_own_tentative_state(actions, observation_size):
    critic = ESNCritic(
        3, 25, observation_size=observation_size, actions=actions, density=0.3, seed=1
    )
    C, A = critic.actions.shape
    assert critic.reservoir.input_size == observation_size + A
    assert critic.num_features == 2 * (observation_size + A + 1 + 25)
    critic.readout.weight.data.normal_()
    obs = torch.randn(3, observation_size, dtype=torch.float64)
    q = critic.q_values(obs)
    assert q.shape == (3, C)
    for c in range(C):  # candidate c: one step with (obs, encoding of c)
        u = torch.cat([obs, critic.actions[c].expand(3, A)], -1)
        h = critic.reservoir.step(u, torch.zeros(3, 25, dtype=torch.float64))
        z = critic.features(torch.cat([u, torch.full((3, 1), 0.2, dtype=torch.float64)], -1), h)
        torch.testing.assert_close(q[:, c], critic.readout(z)[:, 0], rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match=rf"obs must have shape \(3, {observation_size}\)"):
        critic.q_values(torch.zeros(3, observation_size + 1, dtype=torch.float64))


@pytest.mark.parametrize("squares", [True, False])
def test_candidate_features_written_in_place_equal_the_concatenated_features(squares):
    critic = ESNCritic(4, 30, observation_size=2, density=0.2, squares=squares, seed=2)
    critic.h.normal_(0, 0.3)
    obs = torch.randn(4, 2, dtype=torch.float64)
    u = torch.cat([obs.unsqueeze(1).expand(4, 3, 2), critic.action_bias.expand(4, 3, -1)], -1)
    with torch.no_grad():
        expected = critic.features(u, critic.reservoir.candidate_steps(u[..., :-1], critic.h))
        assert torch.equal(critic.candidate_features(obs), expected)


@pytest.mark.parametrize("actions", [(-1.0, 1.0), 5])
def test_fnn_and_table_critics_take_any_number_of_actions(actions):
    fnn = FNNCritic(2, 4, observation_size=4, actions=actions, seed=0)
    C = fnn.num_actions
    q = fnn.q_values(torch.randn(2, 4, dtype=torch.float64))
    assert q.shape == (2, C)
    memory = fnn.commit(torch.tensor([0, C - 1]))
    assert memory.shape == (2, 4 + fnn.actions.shape[1])
    table = TableCritic(2, num_actions=C)
    assert table.q_values(torch.zeros(2, 2, dtype=torch.float64)).shape == (2, C)
    index = table.commit(torch.tensor([C - 1, 0]))
    table.update(index, torch.tensor([-1.0, -2.0], dtype=torch.float64), 1.0)
    assert table.q_values(torch.zeros(2, 2, dtype=torch.float64))[0, C - 1] == -1.0


def test_a_reset_at_a_seen_first_observation_reuses_its_rest_state_exactly():
    """Every Acrobot episode starts in the dead hang: the second reset copies the first's
    solve, which is bit for bit what a fresh solve gives; new weights or iterations (or a
    new first observation) solve again."""
    critic = ESNCritic(3, 20, density=0.2, episode_start="rest", seed=0)
    hang = torch.tensor([[0.5], [0.5], [0.5]], dtype=torch.float64)
    critic.reset(None, hang)
    first = critic.h.clone()
    critic.q_values(hang)
    critic.commit(torch.tensor([0, 1, 2]))
    critic.reset(torch.tensor([True, False, True]), hang)
    assert torch.equal(critic.h[[0, 2]], first[[0, 2]])
    u = torch.cat([hang, torch.zeros_like(hang)], -1)
    solve = dict(tolerance=None)  # the critic's: rest_iterations steps exactly
    assert torch.equal(first, critic.reservoir.rest_state(u, instances=torch.arange(3), **solve))
    alone = critic.reservoir.rest_state(u[2:], instances=torch.tensor([2]), **solve)
    assert torch.equal(first[2:], alone)
    moved = torch.tensor([[0.5], [0.2], [0.5]], dtype=torch.float64)
    critic.reset(None, moved)
    fresh = critic.reservoir.rest_state(
        torch.cat([moved, torch.zeros_like(moved)], -1), tolerance=None
    )
    torch.testing.assert_close(critic.h, fresh, rtol=0, atol=1e-12)
    assert not torch.equal(critic.h[1], first[1])
    with torch.no_grad():
        critic.reservoir.spectral_radius.mul_(0.5)  # in place: the cached states no longer hold
    critic.reset(None, moved)
    assert not torch.equal(critic.h, fresh)
    torch.testing.assert_close(
        critic.h,
        critic.reservoir.rest_state(
            torch.cat([moved, torch.zeros_like(moved)], -1), tolerance=None
        ),
        rtol=0,
        atol=1e-12,
    )


def test_per_trial_reservoir_settings_equal_critics_built_with_each_setting():
    """α, σ_in, λ and the seed given per trial: trial b is the critic built with trial b's
    values alone (the screen of experiments.reservoir_screen relies on it)."""
    radius, scale, leak = [0.5, 0.95, 0.7], [0.3, 0.14, 0.05], [0.2, 0.9, 0.45]
    seeds = [4, 4, 9]
    kwargs = dict(observation_size=2, density=0.2, decay=0.9, episode_start="rest")
    batch = ESNCritic(
        3, 30, spectral_radius=radius, input_scale=scale, leak_rate=leak, seed=seeds, **kwargs
    )
    obs = torch.randn(3, 2, dtype=torch.float64)
    batch.readout.weight.data.normal_()
    batch.reset(obs=obs)
    rest = batch.h.clone()
    action = torch.tensor([2, 0, 1])
    q = batch.q_values(obs)
    z = batch.commit(action)
    for b in range(3):
        alone = ESNCritic(
            1,
            30,
            spectral_radius=radius[b],
            input_scale=scale[b],
            leak_rate=leak[b],
            seed=seeds[b],
            **kwargs,
        )
        alone.readout.weight.data.copy_(batch.readout.weight.data[b : b + 1])
        alone.reset(obs=obs[b : b + 1])
        assert torch.equal(alone.h[0], rest[b])
        assert torch.equal(alone.q_values(obs[b : b + 1])[0], q[b])
        assert torch.equal(alone.commit(action[b : b + 1])[0], z[b])
    # the same seed under two settings: the same unit-radius draw, scaled differently
    basis = batch.reservoir.recurrent_basis.to_dense()
    assert torch.equal(basis[0], basis[1]) and not torch.equal(basis[0], basis[2])


def test_rest_starts_of_near_singular_reservoirs_stay_bounded():
    """Time constant 0.44, decay 0.9, Δt 0.05 and radius 0.9: the linearised start of some
    trials' rest states was 1e10; every start now lies in the ±1/decay box, and with a
    tolerance it is the fixed point."""
    settings = dict(time_constant=0.44, decay=0.9, dt=0.05, spectral_radius=0.9, seed=0)
    obs = torch.full((30, 1), -0.5, dtype=torch.float64)
    critic = ESNCritic(30, 100, episode_start="rest", **settings)
    critic.reset(None, obs)
    assert critic.h.abs().max() <= 1 / 0.9
    solved = ESNCritic(30, 100, episode_start="rest", rest_tolerance=1e-6, **settings)
    solved.reset(None, obs)
    u = torch.cat([obs, torch.zeros_like(obs)], -1)
    assert (solved.reservoir.step(u, solved.h) - solved.h).abs().max() <= 1e-6
