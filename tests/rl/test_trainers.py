import pytest
import torch

from rl.critics import ESNCritic, FNNCritic, TableCritic
from rl.envs import MountainCar
from rl.envs.base import BatchedEnv
from rl.metrics import EscapeRecorder, final_five
from rl.schedules import ESN_EPSILON, PiecewiseConstant, StagedSchedule
from rl.trainers import Exploration, FiniteHorizonTrainer, SarsaTrainer, finite_horizon_targets
from torch_esn import Readout


def test_finite_horizon_targets_stop_at_episode_ends():
    # one trial; the goal (reward 0, done) is reached at row 2, a new episode follows
    rewards = torch.tensor([-1.0, -1.0, 0.0, -1.0, -1.0, -1.0]).view(6, 1)
    dones = torch.tensor([False, False, True, False, False, False]).view(6, 1)
    targets, complete = finite_horizon_targets(rewards, dones, horizon=3)
    assert targets[:, 0].tolist() == [-2.0, -1.0, 0.0, -3.0, -2.0, -1.0]
    assert complete[:, 0].tolist() == [True, True, True, True, False, False]
    discounted, _ = finite_horizon_targets(rewards, dones, horizon=3, gamma=0.5)
    assert discounted[:, 0].tolist()[:4] == [-1.5, -1.0, 0.0, -1.75]


def test_schedules_switch_at_the_right_steps():
    schedule = StagedSchedule(ESN_EPSILON, repeats=2)
    assert schedule.total_steps == 62_000
    assert schedule.restarts()[:4] == [0, 1000, 2000, 7000]
    values = [schedule(s) for s in (0, 1999, 2000, 11_999, 12_000, 61_999)]
    assert values == [0.8, 0.8, 0.8, 0.8, 0.5, 0.01]
    mmcp = PiecewiseConstant.switched_at(
        [0.8, 0.5, 0.3, 0.1, 0.05, 0.01, 0.0], [35_000, 50_000, 65_000, 80_000, 95_000, 110_000]
    )
    assert [mmcp(s) for s in (34_999, 35_000, 109_999, 110_000)] == [0.8, 0.5, 0.01, 0.0]


def test_escape_recorder_and_final_five():
    recorder = EscapeRecorder(2, every=10)
    for t in range(70):
        recorder.update(torch.tensor([t % 5 == 0, t % 10 == 0]))
    assert recorder.records.shape == (7, 2)
    assert final_five(recorder.records).tolist() == [2.0, 1.0]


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


class _LoggingTrainer(FiniteHorizonTrainer):
    """Keeps a copy of every row and the row ranges of the pushed blocks."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.pushed, self.consumed = [], 0
        self.log = [torch.empty(0)] * 4  # z, rewards, dones, random; (B, rows, ·)

    def fit(self, step=None):
        rows = [r.transpose(0, 1).clone() for r in self.buffer.rows()]  # (B, T, ·)
        before = self.buffer.len
        super().fit(step)
        used = before - self.buffer.len
        # the rows fitted now; the rest come back at the next fit
        self.log = [
            r if not len(log) else torch.cat([log[:, : self.consumed], r], 1)
            for log, r in zip(self.log, rows, strict=True)
        ]
        self.pushed.append((self.consumed, self.consumed + used))
        self.consumed += used


@pytest.mark.parametrize("fit_random, standardize", [(False, False), (True, True)])
def test_windowed_statistics_equal_a_fresh_regression_on_the_same_rows(fit_random, standardize):
    B, horizon = 2, 5
    env = MountainCar(B, seed=0)
    critic = ESNCritic(B, 20, density=0.2, seed=0)
    trainer = _LoggingTrainer(
        env,
        critic,
        Exploration(lambda s: 0.5, hold=5),
        horizon=horizon,
        window=1000,
        fit_every=250,
        ridge=1e-3,
        fit_random=fit_random,
        standardize=standardize,
        seed=0,
    )
    trainer.run(2000)
    start = trainer.pushed[-4][0]  # the window holds the last 1000 // 250 = 4 blocks
    end = trainer.pushed[-1][1]
    z, rewards, dones, random = trainer.log  # ends with the rows that completed the horizons
    targets, _ = finite_horizon_targets(rewards.mT, dones.mT, horizon)
    fresh = Readout(critic.num_features, 1, instances=B, ridge=1e-3, dtype=torch.float64)
    stats = fresh.statistics(
        z[:, start:end],
        targets[start:end].mT.unsqueeze(-1),
        None if fit_random else (~random[:, start:end]).double(),
    )
    fresh.fit_statistics(stats, standardize=standardize)
    assert bool(random[:, start:end].any())  # random rows were there to be left out or kept
    torch.testing.assert_close(critic.readout.weight, fresh.weight, rtol=1e-7, atol=1e-9)


def test_batched_trials_equal_single_trial_runs():
    probe = torch.tensor([[-1.0], [-0.3], [0.4]], dtype=torch.float64)

    def run(trials, seed, obs):
        env = MountainCar(trials, seed=seed)
        # Well-conditioned on purpose: the batched and single fits round differently
        # (1e-15), and a near-singular solve would amplify that into different greedy picks.
        critic = ESNCritic(trials, 20, density=0.2, input_scale=1.0, seed=seed)
        trainer = FiniteHorizonTrainer(
            env,
            critic,
            Exploration(lambda s: 0.3, hold=5),
            horizon=10,
            window=2000,
            fit_every=500,
            ridge=1.0,
            seed=seed,
        )
        records = trainer.run(3000)
        critic.reset()
        return records, critic.q_values(obs)

    records, q = run(3, 5, probe)
    for b in range(3):
        single_records, single_q = run(1, 5 + b, probe[b : b + 1])
        assert torch.equal(records[:, b], single_records[:, 0])
        # the readouts predict the same Q (the constant features b and b² may split their
        # weight differently by rounding, which changes no prediction)
        torch.testing.assert_close(q[b], single_q[0], rtol=1e-7, atol=1e-7)


class Corridor(BatchedEnv):
    """A coarse problem with a known optimum: positions 0..9 on a line, actions move
    −1, 0, +1, the goal is position 9. Observed as (x, ẋ) = (−1.2 + 0.1 p, 0) so every
    position is its own TableCritic cell. Optimal steps to goal from p: 9 − p."""

    state_size = 2

    def _initial_state(self, mask):
        p = (self.rng.uniform(mask, self.dtype) * 9).floor()
        return torch.stack([p, torch.zeros_like(p)], -1)

    def _advance(self, state, force):
        p = (state[:, 0] + force).clamp(0, 9)
        return torch.stack([p, state[:, 1]], -1)

    def _terminated(self, state):
        return state[:, 0] >= 9

    @property
    def observation(self):
        return torch.stack([-1.2 + 0.1 * self.full_state[:, 0], self.full_state[:, 1]], -1)


def test_table_critic_converges_to_the_optimal_values_on_a_coarse_problem():
    env = Corridor(4, seed=0)
    critic = TableCritic(4)
    # SARSA learns the values of the policy it follows: explore, then follow the greedy one
    schedule = PiecewiseConstant.switched_at([0.1, 0.0], [15_000])
    SarsaTrainer(env, critic, Exploration(schedule), rate=0.5, gamma=1.0, seed=0).run(25_000)
    p = torch.arange(9, dtype=torch.float64)
    obs = torch.stack([-1.2 + 0.1 * p, torch.zeros(9, dtype=torch.float64)], -1)
    for b in range(4):
        table = TableCritic(1)
        table.table.copy_(critic.table[b : b + 1])
        q = torch.cat([table.q_values(o.view(1, 2)) for o in obs])
        assert q.argmax(-1).tolist() == [2] * 9  # always +1: the optimal policy
        # Q(p, +1) = −(steps after this one) = −(8 − p): rewards −1 per step, 0 on the goal
        torch.testing.assert_close(q[:, 2], -(8 - p), rtol=0, atol=1e-3)


def test_sarsa_learns_nothing_from_a_time_out():
    greedy = Exploration(PiecewiseConstant((0.0,), ()))
    # one-step episodes: every transition is cut off (or reaches the goal with r = 0 = Q₀)
    critic = TableCritic(4)
    SarsaTrainer(Corridor(4, seed=0, max_steps=1), critic, greedy, rate=0.5, seed=0).run(500)
    assert bool((critic.table == 0).all())
    # two-step episodes: the first transition bootstraps from the second and is learned
    critic = TableCritic(4)
    SarsaTrainer(Corridor(4, seed=0, max_steps=2), critic, greedy, rate=0.5, seed=0).run(500)
    assert float(critic.table.min()) < -0.4


def test_critic_sizes_match_the_thesis():
    assert ESNCritic(2, 100, seed=0).num_features == 206  # 2 (M + N), M = 3: (x, a, b)
    assert TableCritic(1).table[0].numel() == 2970  # 18 × 55 × 3


def test_fnn_td_step_equals_an_autograd_gradient_step():
    from rl.critics import FNNCritic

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
    from rl.critics import FNNCritic

    critic = FNNCritic(2, 4, observation_size=1, frames=2, seed=1)
    first = torch.tensor([[0.1], [0.2]], dtype=torch.float64)
    second = torch.tensor([[0.3], [0.4]], dtype=torch.float64)
    critic.q_values(first)
    critic.commit(torch.tensor([1, 1]))  # acting on a frame makes it the previous one
    x = critic.inputs(second, critic.actions.expand(2, 3))
    assert x[0, 0].tolist() == [0.3, 0.1, -1.0]
    critic.reset(torch.tensor([True, False]))
    assert critic.inputs(second, critic.actions.expand(2, 3))[:, 0, 1].tolist() == [0.0, 0.2]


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


def test_esn_td_learns_the_values_of_a_fixed_policy_on_the_corridor():
    # Always +1 from random starts: Q(p, +1) = −(8 − p) with γ = 1 and rewards −1, 0 at
    # the goal. The reservoir sees the position; TD(0) on its readout should approach the
    # true values in the states the policy visits.
    env = Corridor(2, seed=0)
    critic = ESNCritic(2, 30, observation_size=2, density=0.3, input_scale=0.5, seed=0)
    trainer = SarsaTrainer(env, critic, Exploration(lambda s: 0.0), rate=0.02, gamma=1.0, seed=0)
    trainer.choose = lambda q, step: (torch.full((2,), 2), torch.zeros(2, dtype=torch.bool))
    trainer.run(20_000)
    errors = []
    for p in range(9):
        critic.reset()
        obs = torch.tensor([[-1.2 + 0.1 * p, 0.0]] * 2, dtype=torch.float64)
        errors.append(critic.q_values(obs)[:, 2] + (8 - p))
    assert torch.stack(errors).abs().max() < 1.0


def test_compare_matches_scipy_and_orders_groups():
    from scipy import stats

    from rl.metrics import compare

    g = torch.Generator().manual_seed(0)
    a = 30 + 3 * torch.randn(30, generator=g, dtype=torch.float64)
    b = 20 + 8 * torch.randn(25, generator=g, dtype=torch.float64)
    result = compare(a, b)
    assert result["welch_p"] == stats.ttest_ind(a.numpy(), b.numpy(), equal_var=False).pvalue
    assert result["low"] < result["difference"] < result["high"]
    assert result["welch_p"] < 1e-3 and result["mann_whitney_p"] < 1e-3  # 10 apart: clear
    same = compare(a, a.flip(0))
    assert same["welch_p"] > 0.99 and abs(same["difference"]) < 1e-12


@pytest.mark.parametrize("critic_name", ["table", "fnn", "esn-td"])
def test_batched_sarsa_trials_equal_single_trial_runs(critic_name):
    from rl.critics import FNNCritic

    def run(trials, seed):
        if critic_name == "table":
            env, critic, rate = (
                MountainCar(trials, seed=seed, observe="full"),
                TableCritic(trials),
                0.5,
            )
        elif critic_name == "fnn":
            env = MountainCar(trials, seed=seed, observe="full")
            critic, rate = FNNCritic(trials, 8, seed=seed), 1.0
        else:
            env = MountainCar(trials, seed=seed)
            critic, rate = ESNCritic(trials, 20, density=0.2, seed=seed), 0.01
        trainer = SarsaTrainer(
            env, critic, Exploration(lambda s: 0.5, hold=5), rate=rate, gamma=0.95, seed=seed
        )
        records = trainer.run(3000)
        return records, trainer.pending[0]  # and the memory of the last choice

    records, memory = run(3, 11)
    assert records.sum() > 0  # goals were reached: there was something to learn from
    for b in range(3):
        single_records, single_memory = run(1, 11 + b)
        assert torch.equal(records[:, b], single_records[:, 0])
        torch.testing.assert_close(memory[b], single_memory[0], rtol=1e-9, atol=1e-12)


def test_goal_shaping_sets_the_environment_attribute_on_schedule():
    from rl.envs import ModifiedMountainCar

    seen = []

    class Watched(ModifiedMountainCar):
        def step(self, action):
            seen.append(self.goal_steps)
            return super().step(action)

    env = Watched(2, seed=0, observe="full")
    trainer = SarsaTrainer(env, TableCritic(2), Exploration(lambda s: 1.0), seed=0)
    trainer.run(30, shaping={"goal_steps": PiecewiseConstant((3, 5, 7), (10, 20))})
    assert seen == [3] * 10 + [5] * 10 + [7] * 10
    with pytest.raises(ValueError, match="x_goal"):
        trainer.run(5, shaping={"x_goal": lambda s: 0.0})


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


@pytest.mark.parametrize("make", ["esn-lr-rest", "nn-2frame-rest"])
def test_batched_trials_equal_single_trial_runs_with_rest_starts(make):
    def run(trials, seed):
        env = MountainCar(trials, seed=seed)
        exploration = Exploration(lambda s: 0.3, hold=5)
        if make == "esn-lr-rest":
            critic = ESNCritic(
                trials, 20, density=0.2, input_scale=1.0, episode_start="rest", seed=seed
            )
            trainer = FiniteHorizonTrainer(
                env, critic, exploration, horizon=10, window=2000, fit_every=500, ridge=1.0,
                seed=seed,
            )  # fmt: skip
        else:
            critic = FNNCritic(
                trials, 8, observation_size=1, frames=2, episode_start="rest", seed=seed
            )
            trainer = SarsaTrainer(env, critic, exploration, rate=1.0, gamma=0.95, seed=seed)
        return trainer.run(3000)

    records = run(3, 5)
    assert records.sum() > 0
    for b in range(3):
        assert torch.equal(records[:, b], run(1, 5 + b)[:, 0])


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
