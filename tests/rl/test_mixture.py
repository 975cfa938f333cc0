"""The mixture-of-readouts critic (ch. 7.3) and ridge regression towards a prior."""

import numpy as np
import pytest
import torch

from rl.critics import ESNCritic, MixtureCritic
from rl.envs import MountainCar
from rl.trainers import Exploration, SarsaTrainer
from torch_esn import Readout, RidgeStatistics

from .problems import near_goal_trainer

COMMON = dict(density=0.2, episode_start="rest")


def trainer_for(critic, trials, seed, steps=None):
    trainer = near_goal_trainer(critic, trials, seed, fit_random=True)
    return trainer, None if steps is None else trainer.run(steps)


def test_one_component_is_the_plain_critic_exactly():
    plain, records = trainer_for(ESNCritic(3, 30, seed=5, **COMMON), 3, 1, 4000)
    mixed, mixed_records = trainer_for(
        MixtureCritic(3, 30, components=1, seed=5, **COMMON), 3, 1, 4000
    )
    assert torch.equal(records, mixed_records) and int(records.sum()) > 0
    assert torch.equal(plain.critic.readout.weight, mixed.critic.readout.weight)
    obs = torch.tensor([[-0.5], [0.1], [-1.0]], dtype=torch.float64)
    assert torch.equal(plain.critic.q_values(obs), mixed.critic.q_values(obs))


def test_each_component_is_fitted_on_the_rows_its_gate_assigns():
    trainer, _ = trainer_for(MixtureCritic(2, 30, components=3, seed=0, **COMMON), 2, 0)
    trainer.run(500)  # the first fit: the 481 rows whose 20-step horizon is complete
    critic = trainer.critic
    stored = trainer.buffer.rows()
    assert bool(critic.gate.fitted) and trainer.buffer.len == 19
    counts = trainer.window.total.count.view(2, 3)
    assert counts.sum(1).tolist() == [481.0, 481.0] and (counts > 0).all()
    labels = critic.components_of(stored["z"].transpose(0, 1), stored["gate_extra"].transpose(0, 1))
    assert torch.equal(labels, stored["component"].mT)  # the rows left, relabelled too
    # each component's readout solves its own rows' statistics
    total = trainer.window.total
    expected = total.solve(1e-3, standardize=True)
    torch.testing.assert_close(critic.readout.coefficients(), expected, rtol=0, atol=0)


def test_q_is_the_readout_of_the_gated_component():
    trainer, _ = trainer_for(MixtureCritic(2, 30, components=3, seed=2, **COMMON), 2, 3, 1500)
    critic = trainer.critic
    obs = torch.tensor([[-0.5], [0.2]], dtype=torch.float64)
    q = critic.q_values(obs)
    z = critic.pending_choice()  # (B, C, F), the candidates just scored
    g = (z[..., critic.state_columns] - critic.gate_center[:, None]) / critic.gate_scale[:, None]
    nearest = torch.cdist(g, critic.gate.centers).argmin(-1)  # (B, C)
    weight = critic.readout.weight.view(2, 3, -1)
    bias = critic.readout.bias.view(2, 3)
    for b in range(2):
        for c in range(3):
            k = int(nearest[b, c])
            manual = weight[b, k] @ z[b, c] + bias[b, k]
            torch.testing.assert_close(q[b, c], manual, rtol=1e-12, atol=1e-12)


def test_batched_trials_equal_single_runs():
    kwargs = dict(components=3, gate_input="echo+q", refit_gate_every=2, shrinkage=1.0)
    batched, records = trainer_for(MixtureCritic(3, 30, seed=10, **kwargs, **COMMON), 3, 20, 3000)
    for b in range(3):
        single, one = trainer_for(MixtureCritic(1, 30, seed=10 + b, **kwargs, **COMMON), 1, 20 + b)
        one = single.run(3000)
        assert torch.equal(one[:, 0], records[:, b])
        w = batched.critic.readout.weight.view(3, 3, -1)[b]
        torch.testing.assert_close(w, single.critic.readout.weight.view(3, -1), rtol=0, atol=0)
    assert int(batched.critic.gate_fits) == 3  # fits 1, 3, 5 of 6: the refits of every 2


def test_gate_refits_stop_after_the_given_number_and_the_window_then_keeps_growing():
    kwargs = dict(components=3, gate_input="delay", refit_gate_every=2, shrinkage=1.0)
    capped, _ = trainer_for(MixtureCritic(2, 30, seed=4, gate_refits=1, **kwargs, **COMMON), 2, 7)
    free, _ = trainer_for(MixtureCritic(2, 30, seed=4, **kwargs, **COMMON), 2, 7)
    capped.run(1500)  # fits 1, 2, 3: the gate fitted at 1, refitted at 3 in both
    free.run(1500)
    assert int(capped.critic.gate_fits) == int(free.critic.gate_fits) == 2
    assert torch.equal(capped.critic.readout.weight, free.critic.readout.weight)
    capped.run(3000)  # to step 3000, fits 4 … 6: the free gate refits at fit 5, the capped not
    free.run(3000)
    assert int(capped.critic.gate_fits) == 2 and int(free.critic.gate_fits) == 3
    # the capped window kept every row since its refit; the free one restarted at fit 5
    assert float(capped.window.total.count.sum()) > float(free.window.total.count.sum())


def test_echo_and_q_gating_uses_the_previous_q_and_forgets_it_at_an_episode_start():
    critic = MixtureCritic(2, 20, components=2, gate_input="echo+q", seed=0, **COMMON)
    critic.reset(None, torch.tensor([[-0.5], [-0.4]], dtype=torch.float64))
    critic.readout.bias.data.fill_(2.0)  # every Q is 2
    critic.q_values(torch.tensor([[-0.5], [-0.4]], dtype=torch.float64))
    critic.commit(torch.tensor([0, 1]))
    assert critic.last_q.tolist() == [2.0, 2.0]
    assert critic.chosen_gate_extra.tolist() == [[0.0], [0.0]]
    extra = critic.gate_extra()
    assert critic.gate_vectors(torch.zeros(2, critic.num_features), extra).shape == (2, 21)
    critic.reset(torch.tensor([True, False]), torch.tensor([[-0.5], [-0.4]], dtype=torch.float64))
    assert critic.last_q.tolist() == [0.0, 2.0]


def test_delay_gate_sees_the_last_d_observations_and_the_first_one_at_a_start():
    critic = MixtureCritic(2, 20, components=2, gate_input="delay", delay=3, seed=0, **COMMON)
    assert critic.gate_extra_size == 2 and critic.gate.in_features == 3
    seen = [torch.tensor([[-0.5], [-0.4]], dtype=torch.float64)]
    critic.reset(None, seen[0])
    assert critic.gate_extra().tolist() == [[-0.5, -0.5], [-0.4, -0.4]]
    for t in range(1, 4):
        critic.q_values(seen[-1])
        z = critic.commit(torch.tensor([0, 2]))
        assert torch.equal(critic.gate_vectors(z, critic.chosen_gate_extra)[:, 0], seen[-1][:, 0])
        seen.append(seen[-1] + 0.01 * t)
    # after three steps the history is s₂, s₁ (most recent first); the vector is (s₃, s₂, s₁)
    expected = torch.cat([seen[2], seen[1]], -1)
    assert torch.equal(critic.gate_extra(), expected)
    z = critic.candidate_features(seen[3])
    g = critic.gate_vectors(z, critic.gate_extra()[:, None].expand(2, 3, 2))
    assert torch.equal(g[:, 1], torch.cat([seen[3], seen[2], seen[1]], -1))
    critic.reset(torch.tensor([False, True]), seen[3])
    assert torch.equal(critic.gate_extra()[1], seen[3][1].repeat(2))
    assert torch.equal(critic.gate_extra()[0], expected[0])


def test_difference_gate_sees_the_position_and_its_last_changes():
    kwargs = dict(components=2, delay=3, seed=0, **COMMON)
    delay = MixtureCritic(2, 20, gate_input="delay", **kwargs)
    difference = MixtureCritic(2, 20, gate_input="difference", **kwargs)
    obs = torch.tensor([[-0.5], [-0.4]], dtype=torch.float64)
    for critic in (delay, difference):
        critic.reset(None, obs)
        for t in range(3):
            critic.q_values(obs + 0.01 * t**2)
            critic.commit(torch.tensor([0, 2]))
    z = delay.candidate_features(obs + 0.3)
    assert torch.equal(z, difference.candidate_features(obs + 0.3))
    s = delay.gate_vectors(z, delay.gate_extra()[:, None].expand(2, 3, 2))  # (s₃, s₂, s₁)
    d = difference.gate_vectors(z, difference.gate_extra()[:, None].expand(2, 3, 2))
    expected = torch.stack([s[..., 0], s[..., 0] - s[..., 1], s[..., 1] - s[..., 2]], -1)
    assert torch.equal(d, expected)


def test_gaussian_mixture_gate_labels_are_scikit_learns_for_its_parameters():
    sklearn = pytest.importorskip("sklearn.mixture")
    critic = MixtureCritic(
        2, 30, components=3, gate="gaussian-mixture", gate_input="delay", seed=4, **COMMON
    )
    trainer, _ = trainer_for(critic, 2, 6)
    trainer.run(499)  # one step before the first fit: 499 rows buffered, no gate yet
    stored = trainer.buffer.rows()
    z, extra = stored["z"].transpose(0, 1), stored["gate_extra"].transpose(0, 1)
    critic.fit_gate(z, extra)
    labels = critic.components_of(z, extra)
    g = (critic.gate_vectors(z, extra) - critic.gate_center[:, None]) / critic.gate_scale[:, None]
    torch.testing.assert_close(g.mean(1), torch.zeros(2, 2, dtype=g.dtype), rtol=0, atol=1e-12)
    for b in range(2):
        reference = sklearn.GaussianMixture(3, covariance_type="diag")
        reference.weights_ = critic.gate.weights[b].numpy()
        reference.means_ = critic.gate.means[b].numpy()
        reference.precisions_cholesky_ = critic.gate.precisions_cholesky[b].numpy()
        reference.covariances_ = 1 / reference.precisions_cholesky_**2
        assert np.array_equal(reference.predict(g[b].numpy()), labels[b].numpy())
        assert len(np.unique(labels[b].numpy())) == 3
        # EM stopped at scikit-learn's criterion: one more step barely moves the means
        step = sklearn.GaussianMixture(
            3,
            covariance_type="diag",
            weights_init=reference.weights_,
            means_init=reference.means_,
            precisions_init=reference.precisions_cholesky_**2,
            max_iter=1,
        )
        with pytest.warns(UserWarning):  # "did not converge" in one iteration
            step.fit(g[b].numpy())
        np.testing.assert_allclose(step.means_, reference.means_, atol=0.05)


def test_gaussian_mixture_gate_survives_a_constant_gate_column_and_single_row_parts():
    """At the first fit every previous Q is 0: the echo+q gate's last column is constant, so
    every part's variance there is 0 before regularisation (EM would divide by it)."""
    critic = MixtureCritic(
        2, 30, components=3, gate="gaussian-mixture", gate_input="echo+q", seed=1, **COMMON
    )
    trainer, _ = trainer_for(critic, 2, 4)
    trainer.run(500)
    assert bool(torch.isfinite(critic.gate.weights).all())
    counts = trainer.window.total.count.view(2, 3)
    assert (counts > 0).sum(1).tolist() == [3, 3]  # every component gets rows
    from rl.critics.mixture import _partition_moments

    g = torch.tensor([[[0.0, 1.0], [2.0, 1.0], [4.0, 1.0]]], dtype=torch.float64)
    start = _partition_moments(g, torch.tensor([[0, 0, 1]]), 3, 1e-6)
    assert start["covariances"][0, 1].tolist() == [1e-6, 1e-6]  # one row: reg_covar only
    assert start["covariances"][0, 0].tolist() == [1.0 + 1e-6, 1e-6]
    assert start["covariances"][0, 2].tolist() == [1.0, 1.0]  # empty: unit variance
    torch.testing.assert_close(start["means"][0, 2], g[0].mean(0))


def test_delay_and_gaussian_mixture_gating_batched_equal_single_runs():
    kwargs = dict(components=2, gate_input="delay", gate="gaussian-mixture", shrinkage=1.0)
    batched, records = trainer_for(MixtureCritic(2, 30, seed=3, **kwargs, **COMMON), 2, 8, 2000)
    for b in range(2):
        single, _ = trainer_for(MixtureCritic(1, 30, seed=3 + b, **kwargs, **COMMON), 1, 8 + b)
        assert torch.equal(single.run(2000)[:, 0], records[:, b])
        w = batched.critic.readout.weight.view(2, 2, -1)[b]
        torch.testing.assert_close(w, single.critic.readout.weight.view(2, -1), rtol=0, atol=0)


def test_bad_settings_and_td_training_are_refused():
    with pytest.raises(ValueError, match="components must be a positive integer"):
        MixtureCritic(2, 20, components=0, density=0.2)
    with pytest.raises(ValueError, match="gate_input must be one of"):
        MixtureCritic(2, 20, gate_input="q")
    with pytest.raises(ValueError, match="delay must be an integer of at least 2"):
        MixtureCritic(2, 20, gate_input="delay", delay=1)
    with pytest.raises(ValueError, match="gate must be one of"):
        MixtureCritic(2, 20, gate="em")
    with pytest.raises(ValueError, match="shrinkage must be a positive number"):
        MixtureCritic(2, 20, shrinkage=-1.0)
    with pytest.raises(ValueError, match="gate_refits must be a positive integer"):
        MixtureCritic(2, 20, refit_gate_every=2, gate_refits=0)
    with pytest.raises(ValueError, match="gate_refits needs refit_gate_every"):
        MixtureCritic(2, 20, gate_refits=1)
    critic = MixtureCritic(2, 20, components=2, seed=0, density=0.2)
    with pytest.raises(TypeError, match=r"SarsaTrainer needs a critic implementing .*TDCritic"):
        SarsaTrainer(MountainCar(2), critic, Exploration(lambda s: 0.0))


def test_ridge_towards_a_prior_is_least_squares_on_augmented_rows():
    # min Σ w (y − C·z̃)² + λ Σ d_i (C_i − C0_i)²  ≡  least squares on the rows plus one
    # row per coefficient, sqrt(λ d_i) e_i with target sqrt(λ d_i) C0_i (numpy's lstsq)
    g = torch.Generator().manual_seed(0)
    z = torch.randn(2, 40, 3, generator=g, dtype=torch.float64) * torch.tensor([1.0, 5.0, 0.1])
    y = torch.randn(2, 40, 1, generator=g, dtype=torch.float64)
    w = torch.rand(2, 40, generator=g, dtype=torch.float64)
    stats = RidgeStatistics.from_data(z, y, w, instances=2)
    prior = torch.randn(2, 4, 1, generator=g, dtype=torch.float64)
    lam = 0.7
    ours = stats.solve_towards(prior, lam, standardize=True)
    penalty = stats.penalty(True)  # n σ² per feature, the bias n
    for e in range(2):
        design = np.hstack([z[e].numpy(), np.ones((40, 1))]) * np.sqrt(w[e].numpy())[:, None]
        target = y[e, :, 0].numpy() * np.sqrt(w[e].numpy())
        root = np.sqrt(lam * penalty[e].numpy())
        design = np.vstack([design, np.diag(root)])
        target = np.concatenate([target, root * prior[e, :, 0].numpy()])
        expected = np.linalg.lstsq(design, target, rcond=None)[0]
        np.testing.assert_allclose(ours[e, :, 0].numpy(), expected, rtol=1e-9, atol=1e-12)
    far = stats.solve_towards(prior, 1e12)
    torch.testing.assert_close(far, prior, rtol=0, atol=1e-6)
    empty = RidgeStatistics.from_data(z, y, torch.zeros_like(w), instances=2)
    torch.testing.assert_close(empty.solve_towards(prior, lam), prior)  # no rows: the prior
    with pytest.raises(ValueError, match="strength must be positive"):
        stats.solve_towards(prior, 0.0)
    with pytest.raises(ValueError, match="prior must have"):
        stats.solve_towards(prior[:, :2], lam)


def test_a_component_with_few_rows_stays_nearer_the_global_readout():
    # two components of one trial: 400 rows on one line, 8 rows on another; shrunk with
    # one penalty, the small one moves less far from the global fit than the large one
    g = torch.Generator().manual_seed(1)
    z = torch.randn(1, 408, 2, generator=g, dtype=torch.float64)
    y = torch.cat(
        [
            z[0, :400] @ torch.tensor([1.0, 2.0], dtype=torch.float64),
            z[0, 400:] @ torch.tensor([-3.0, 1.0], dtype=torch.float64),
        ]
    )
    labels = torch.cat([torch.zeros(400), torch.ones(8)]).bool()
    parts = [
        RidgeStatistics.from_data(z, y.view(1, -1, 1), (labels == k).double().view(1, -1))
        for k in (False, True)
    ]
    stats = RidgeStatistics(
        *(
            torch.cat([getattr(p, n) for p in parts])
            for n in ("gram", "cross", "target_power", "count")
        )
    )
    critic = MixtureCritic(1, 20, components=2, shrinkage=1.0, density=0.2, seed=0)
    critic.mixture.experts = Readout(2, 1, instances=2, dtype=torch.float64)  # two features only
    critic.fit_components(stats, ridge=1e-6, standardize=True)
    fitted = critic.readout.coefficients()[:, :2, 0]
    whole = (parts[0] + parts[1]).solve(1e-6, standardize=True)[0, :2, 0]
    own = stats.solve(1e-9, standardize=True)[:, :2, 0]

    def moved(c):  # 0: at the global fit, 1: at the component's own
        return (c - whole).norm(dim=-1) / (own - whole).norm(dim=-1)

    shared = moved(fitted)  # one penalty, n σ² / K: 400 / (400 + 204) and 8 / (8 + 204)
    assert 0.6 < shared[0] < 0.7 and shared[1] < 0.1
    prior = torch.stack([whole, whole]).unsqueeze(-1)
    prior = torch.cat([prior, fitted.new_zeros(2, 1, 1)], 1)  # the bias row
    prior[:, 2, 0] = (parts[0] + parts[1]).solve(1e-6, standardize=True)[0, 2, 0]
    each = moved(stats.solve_towards(prior, 1.0, standardize=True)[:, :2, 0])
    assert abs(float(each[0] - each[1])) < 0.1  # each its own n σ²: both halfway
