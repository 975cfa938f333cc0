import pytest
import torch

from rl.critics import ESNCritic
from rl.envs import MountainCar
from rl.trainers import Exploration, LSTDTrainer, TDStatistics
from rl.trainers.lstd import eligibility, td_statistics

from .problems import OneHotCritic, RandomMDP


class Recording(LSTDTrainer):
    """Keeps every transition (state index, action, next state index, goal, time-out)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.transitions = []

    def env_step(self, step, action):
        s = self.env.full_state[:, 0].clone()
        next_obs, reward, terminated, done = super().env_step(step, action)
        self.transitions.append((s, action.clone(), terminated.clone(), done.clone()))
        return next_obs, reward, terminated, done


def empirical_q(transitions, env, gamma):
    """Q of the empirical model of the recorded transitions: solve
    Q = R̂ + γ P̂ Q directly, with P̂(s', a' | s, a) the observed frequency of each next
    state *and next action* (the certainty-equivalence answer LSTD-Q(0) gives on-policy)."""
    S, C = env.S, env.num_actions
    counts = torch.zeros(S * C, S * C + 1, dtype=torch.float64)  # last column: the goal
    states, actions, goals = (torch.stack(x) for x in list(zip(*transitions, strict=True))[:3])
    pairs = states.long() * C + actions
    for t in range(len(pairs) - 1):  # the last transition has no recorded successor
        counts[pairs[t], S * C if bool(goals[t]) else pairs[t + 1]] += 1
    P = counts / counts.sum(-1, keepdim=True)
    reward = -(1 - P[:, -1])  # −1 per step, 0 into the goal
    return torch.linalg.solve(torch.eye(S * C, dtype=torch.float64) - gamma * P[:, :-1], reward)


@pytest.mark.parametrize("gamma", [1.0, 0.9])
def test_lstd_q0_with_one_hot_features_is_the_exact_q_of_the_behaviour_policy(gamma):
    env = RandomMDP(1, seed=3)
    trainer = Recording(
        env,
        OneHotCritic(1, env.S, env.num_actions),
        Exploration(lambda s: 1.0),
        gamma=gamma,
        window=10_000,
        fit_every=10_000,
        seed=0,
    )
    trainer.run(10_000)  # uniformly random actions: π is uniform
    expected = empirical_q(trainer.transitions, env, gamma)
    torch.testing.assert_close(trainer.critic.readout.weight[0, 0], expected, rtol=1e-9, atol=1e-9)
    # and, with this many samples, close to the true Q^π of the uniform policy
    assert (trainer.critic.readout.weight[0, 0] - true_q(env, gamma)).abs().max() < 0.1


def true_q(env, gamma):
    S, C = env.S, env.num_actions
    reward = -(1 - env.P[..., S])
    policy = torch.full((S, C), 1.0 / C, dtype=torch.float64)
    M = torch.einsum("sat,tb->satb", env.P[..., :S], policy).reshape(S * C, S * C)
    return torch.linalg.solve(torch.eye(S * C, dtype=torch.float64) - gamma * M, reward.flatten())


@pytest.mark.parametrize("gamma", [1.0, 0.95])
def test_lstd_1_on_a_finished_episode_is_the_regression_on_monte_carlo_returns(gamma):
    g = torch.Generator().manual_seed(0)
    T, F = 40, 5
    z = torch.randn(1, T, F, generator=g, dtype=torch.float64)
    rewards = torch.randn(1, T, generator=g, dtype=torch.float64)
    next_z = torch.cat([z[:, 1:], torch.zeros(1, 1, F, dtype=torch.float64)], 1)  # goal at T
    starts = torch.zeros(1, T, dtype=torch.bool)
    starts[0, 0] = True
    traces = eligibility(z, starts, torch.zeros(1, F, dtype=torch.float64), gamma * 1.0)
    stats = td_statistics(
        z, next_z.clone(), rewards, torch.ones(1, T, dtype=torch.float64), traces, gamma
    )
    theta = stats.solve(0.0, bias=False)[0, :, 0]
    returns = torch.zeros(T, dtype=torch.float64)  # G_t = Σ_k γ^k r_{t+k}
    running = 0.0
    for t in reversed(range(T)):
        running = rewards[0, t] + gamma * running
        returns[t] = running
    regression = torch.linalg.lstsq(z[0], returns.unsqueeze(-1)).solution[:, 0]
    torch.testing.assert_close(theta, regression, rtol=1e-9, atol=1e-9)


def test_traces_restart_at_episode_starts():
    z = torch.arange(1.0, 6.0, dtype=torch.float64).view(1, 5, 1)
    starts = torch.tensor([[False, False, True, False, False]])
    carry = torch.tensor([[10.0]], dtype=torch.float64)
    e = eligibility(z, starts, carry, 0.5)
    assert e[0, :, 0].tolist() == [1 + 5.0, 2 + 3.0, 3.0, 4 + 1.5, 5 + 2.75]


class RecordingRows(LSTDTrainer):
    """Keeps every committed feature vector and the public step outcomes."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.rows = []
        commit = self.critic.commit

        def recording(action):
            z = commit(action)
            self.rows.append([z.clone()])
            return z

        self.critic.commit = recording

    def env_step(self, step, action):
        next_obs, reward, terminated, done = super().env_step(step, action)
        self.rows[-1] += [reward.clone(), terminated.clone(), done.clone()]
        return next_obs, reward, terminated, done


B, WINDOW, EVERY, STEPS, GAMMA = 2, 600, 200, 1400, 0.98


def recorded_lstd_run(trace_decay: float, **kwargs):
    """A short LSTD run on Mountain Car that keeps its rows, and those rows' TD terms as a
    fresh accumulation needs them: (trainer, z̃, next z̃, rewards, weights, traces), (B, T − 1, ·)
    except z̃ (B, T, F')."""
    trainer = RecordingRows(
        MountainCar(B, seed=1),
        ESNCritic(B, 15, density=0.3, seed=1),
        Exploration(lambda s: 0.4, hold=4),
        gamma=GAMMA,
        trace_decay=trace_decay,
        window=WINDOW,
        fit_every=EVERY,
        ridge=1e-3,
        seed=1,
        **kwargs,
    )
    trainer.run(STEPS)
    z, reward, goal, done = (
        torch.stack(x).transpose(0, 1) for x in zip(*trainer.rows, strict=True)
    )
    z = torch.cat([z, torch.ones_like(z[..., :1])], -1)
    starts = torch.cat([torch.ones(B, 1, dtype=torch.bool), done[:, :-1]], 1)
    traces = eligibility(
        z, starts, torch.zeros(B, z.shape[-1], dtype=torch.float64), GAMMA * trace_decay
    )
    next_z = torch.where(goal[:, :-1, None], 0.0, z[:, 1:])
    weights = (~(done & ~goal)).double()[:, :-1]
    return trainer, z, next_z, reward, weights, traces


@pytest.mark.parametrize("trace_decay, standardize", [(0.0, False), (0.8, True)])
def test_windowed_lstd_equals_a_fresh_accumulation_over_the_same_rows(trace_decay, standardize):
    trainer, z, next_z, reward, weights, traces = recorded_lstd_run(
        trace_decay, standardize=standardize
    )
    # the window after the last fit: the rows whose successors were known at the last
    # three fits, i.e. rows [steps − window − 1, steps − 1)
    rows = slice(STEPS - WINDOW - 1, STEPS - 1)
    fresh = td_statistics(
        z[:, rows], next_z[:, rows], reward[:, rows], weights[:, rows], traces[:, rows], GAMMA
    )
    expected = fresh.solve(1e-3, standardize=standardize)
    torch.testing.assert_close(
        trainer.critic.readout.coefficients().detach(), expected, rtol=1e-7, atol=1e-8
    )


def test_exponential_lstd_weighs_each_row_by_the_age_of_its_fit():
    """window_shape="exponential": the fit at step (j + 1)·every takes the rows whose
    successors it knows, and at the last fit n they weigh λ^(n − j)."""
    trainer, z, next_z, reward, weights, traces = recorded_lstd_run(0.8, window_shape="exponential")
    fit = (torch.arange(STEPS - 1) + 1) // EVERY  # the fit that pushed row t
    age = (STEPS // EVERY - 1 - fit).double()
    weights = weights * (1 - EVERY / WINDOW) ** age
    rows = slice(0, STEPS - 1)
    fresh = td_statistics(
        z[:, rows], next_z[:, rows], reward[:, rows], weights, traces[:, rows], GAMMA
    )
    torch.testing.assert_close(
        trainer.critic.readout.coefficients().detach(), fresh.solve(1e-3), rtol=1e-7, atol=1e-8
    )


def test_batched_lstd_trials_equal_single_trial_runs():
    def run(trials, seed):
        env = MountainCar(trials, seed=seed)
        critic = ESNCritic(trials, 20, density=0.2, input_scale=1.0, seed=seed)
        trainer = LSTDTrainer(
            env,
            critic,
            Exploration(lambda s: 0.3, hold=5),
            gamma=0.99,
            trace_decay=0.7,
            window=2000,
            fit_every=500,
            ridge=1.0,
            seed=seed,
        )
        return trainer.run(3000)

    records = run(3, 5)
    assert records.sum() > 0
    for b in range(3):
        assert torch.equal(records[:, b], run(1, 5 + b)[:, 0])


def test_td_statistics_add_and_subtract_and_bad_arguments():
    one = TDStatistics(
        *(torch.ones(1, 2, 2), torch.ones(1, 2), torch.ones(1, 2), torch.ones(1, 2), torch.ones(1))
    )
    two = one + one
    assert torch.equal((two - one).A, one.A)
    with pytest.raises(ValueError, match="trace_decay"):
        LSTDTrainer(
            MountainCar(1),
            ESNCritic(1, 10, density=0.5, seed=0),
            Exploration(lambda s: 0.1),
            trace_decay=1.5,
        )


class Snapshot(LSTDTrainer):
    """Keeps the buffered rows of the last fit, as labelled by the gate fitted there."""

    def _block_features(self, z, rows, ready):
        phi = super()._block_features(z, rows, ready)
        self.seen = {k: v.clone() for k, v in rows.items()} | {"ready": ready}
        return phi


def mixture_lstd(critic, trials, seed, trainer=LSTDTrainer, **kwargs):
    settings = dict(gamma=0.95, trace_decay=0.5, window=1500, fit_every=1500, ridge=1e-3)
    return trainer(
        MountainCar(trials, seed=seed, observe="position", x_goal=-0.2),
        critic,
        Exploration(lambda s: 0.3, hold=3),
        seed=seed,
        **{**settings, **kwargs},
    )


def test_lstd_of_a_one_component_mixture_is_the_plain_critic_exactly():
    from rl.critics import MixtureCritic

    common = dict(density=0.2, episode_start="rest", seed=4)
    plain = mixture_lstd(ESNCritic(2, 30, **common), 2, 1, fit_every=500, window=1000)
    mixed = mixture_lstd(
        MixtureCritic(2, 30, components=1, **common), 2, 1, fit_every=500, window=1000
    )
    assert torch.equal(plain.run(3000), mixed.run(3000))
    assert torch.equal(plain.critic.readout.weight, mixed.critic.readout.weight)
    assert torch.equal(plain.critic.readout.bias, mixed.critic.readout.bias)


def test_lstd_of_a_mixture_solves_the_block_feature_system_built_row_by_row():
    """K = 3: θ solves (A + ρ D) θ = b for φ_t = e_{k_t} ⊗ [z_t, 1], built here with a loop
    over the rows (traces restarted at episode starts, no successor into the goal,
    time-outs left out); trial b's block k is its component k's readout."""
    from rl.critics import MixtureCritic

    K, gamma, lam, ridge = 3, 0.95, 0.5, 1e-3
    critic = MixtureCritic(2, 20, components=K, density=0.2, episode_start="rest", seed=2)
    trainer = mixture_lstd(critic, 2, 3, trainer=Snapshot)
    trainer.run(1500)
    seen, ready = trainer.seen, trainer.seen["ready"]
    assert bool(critic.gate.fitted)
    labels = critic.components_of(seen["z"], seen["gate_extra"])
    assert torch.equal(labels, seen["component"])
    for b in range(2):
        z = torch.cat([seen["z"][b], torch.ones(len(seen["z"][b]), 1, dtype=torch.float64)], 1)
        F = z.shape[1]
        phi = torch.zeros(len(z), K * F, dtype=torch.float64)
        for t, k in enumerate(labels[b].tolist()):
            phi[t, k * F : (k + 1) * F] = z[t]
        A = torch.zeros(K * F, K * F, dtype=torch.float64)
        rhs = torch.zeros(K * F, dtype=torch.float64)
        trace = torch.zeros(K * F, dtype=torch.float64)
        goal, done, reward = seen["goal"][b], seen["done"][b], seen["reward"][b]
        for t in range(ready):
            start = t == 0 or bool(done[t - 1])
            trace = phi[t] + (0.0 if start else gamma * lam) * trace
            if bool(done[t]) and not bool(goal[t]):
                continue  # a time-out: no target
            successor = torch.zeros_like(phi[t]) if bool(goal[t]) else phi[t + 1]
            A += torch.outer(trace, phi[t] - gamma * successor)
            rhs += trace * reward[t]
        D = torch.ones(K * F, dtype=torch.float64)
        D[F - 1 :: F] = 0.0  # the K bias columns
        expected = torch.linalg.solve(A + ridge * torch.diag(D), rhs)
        ours = torch.cat(
            [critic.readout.weight.view(2, K, -1)[b], critic.readout.bias.view(2, K, 1)[b]], 1
        )
        torch.testing.assert_close(ours.flatten(), expected, rtol=1e-7, atol=1e-7)
    assert int(trainer.buffer.len) == 1  # the last row waits for its successor


def test_lstd_mixture_trials_batched_equal_single_runs():
    from rl.critics import MixtureCritic

    kwargs = dict(components=2, density=0.2, episode_start="rest", refit_gate_every=2)
    fit = dict(fit_every=500, window=1000)
    batched = mixture_lstd(MixtureCritic(2, 20, seed=6, **kwargs), 2, 9, **fit)
    records = batched.run(2500)
    for b in range(2):
        single = mixture_lstd(MixtureCritic(1, 20, seed=6 + b, **kwargs), 1, 9 + b, **fit)
        assert torch.equal(single.run(2500)[:, 0], records[:, b])
        w = batched.critic.readout.weight.view(2, 2, -1)[b]
        torch.testing.assert_close(w, single.critic.readout.weight.view(2, -1), rtol=0, atol=0)
    assert int(batched.critic.gate_fits) == 3  # fits 1, 3 and 5


def test_lstd_refuses_a_shrunk_mixture_and_a_population():
    from rl.critics import MixtureCritic, VotingCritic

    with pytest.raises(ValueError, match="shrinkage applies to FiniteHorizonTrainer"):
        mixture_lstd(MixtureCritic(1, 20, components=2, shrinkage=1.0, density=0.2), 1, 0)
    voters = VotingCritic(ESNCritic(2, 20, density=0.2, seed=[0, 1]), 2)
    with pytest.raises(ValueError, match="not a voting population"):
        mixture_lstd(voters, 1, 0)
