import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from rl.envs import Acrobot, ModifiedMountainCar, MountainCar


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_acrobot_rk4_matches_gymnasium_acrobot_v1(seed):
    reference = gym.make("Acrobot-v1").unwrapped
    reference.reset(seed=seed)
    ours = Acrobot(1, integrator="rk4", wrap_angles=True, start="gymnasium", max_steps=None)
    ours.set_state(torch.tensor(reference.state).view(1, 4))
    actions = np.random.default_rng(seed).integers(0, 3, 200)
    worst = 0.0
    for a in actions:
        reference.step(int(a))
        ours.step(torch.tensor([int(a)]))
        worst = max(worst, float(np.abs(reference.state - ours.full_state[0].numpy()).max()))
    assert worst <= 1e-6


def test_gymnasium_mountain_car_option_matches_mountain_car_v0():
    reference = gym.make("MountainCar-v0").unwrapped
    reference.reset(seed=3)
    ours = MountainCar(1, dynamics="gymnasium", observe="full")
    ours.set_state(torch.tensor(np.asarray(reference.state, dtype=np.float64)).view(1, 2))
    rng = np.random.default_rng(3)
    for _ in range(300):
        a = int(rng.integers(3))
        _, r_ref, term_ref, _, _ = reference.step(a)
        _, reward, terminated, _, _ = ours.step(torch.tensor([a]))
        np.testing.assert_array_equal(
            np.asarray(reference.state, dtype=np.float64), ours.full_state[0].numpy()
        )
        assert float(reward[0]) == r_ref and bool(terminated[0]) == term_ref


def test_thesis_car_without_action_settles_at_the_valley_floor():
    env = MountainCar(8, seed=0, observe="full")
    env.set_state(torch.stack([torch.linspace(-1.1, 0.3, 8), torch.zeros(8)], -1).double())
    for _ in range(2000):
        env.step(torch.ones(8, dtype=torch.int64))
    torch.testing.assert_close(
        env.full_state[:, 0], torch.full((8,), -math.pi / 6).double(), rtol=0, atol=1e-6
    )
    assert float(env.full_state[:, 1].abs().max()) < 1e-6


def test_explicit_euler_pumps_energy_into_the_valley_oscillation():
    # SPEC §3: with b = 0.3 and Δt = 0.1, |1 + Δt λ| > 1 for the linearised valley
    # oscillation, so explicit Euler amplifies what friction should damp.
    env = MountainCar(1, integrator="explicit", observe="full")
    env.set_state(torch.tensor([[-math.pi / 6 + 0.01, 0.0]], dtype=torch.float64))
    for _ in range(200):
        env.step(torch.ones(1, dtype=torch.int64))
    assert abs(float(env.full_state[0, 0]) + math.pi / 6) > 0.05


def test_mountain_car_wall_goal_and_rewards():
    env = MountainCar(2, observe="full")
    env.set_state(torch.tensor([[-1.19, -1.0], [0.49, 1.0]], dtype=torch.float64))
    obs, reward, terminated, truncated, _ = env.step(torch.tensor([0, 2]))
    assert obs[0].tolist() == [-1.2, 0.0]  # inelastic wall
    assert terminated.tolist() == [False, True] and not truncated.any()
    assert reward.tolist() == [-1.0, 0.0]


def test_acrobot_frictionless_energy_is_conserved_to_fourth_order():
    def energy_drift(dt):
        env = Acrobot(1, integrator="rk4", dt=dt, max_steps=None)
        env.set_state(torch.tensor([[1.0, 0.5, 0.0, 0.0]], dtype=torch.float64))
        e0 = float(env.energy()[0])
        for _ in range(round(2.0 / dt)):
            env.step(torch.tensor([1]))  # index 1: zero torque
        return abs(float(env.energy()[0]) - e0)

    coarse, fine = energy_drift(0.02), energy_drift(0.01)
    assert coarse < 1e-5
    assert 8 < coarse / fine < 40  # halving the step divides the error by ~2^4


@pytest.mark.parametrize("integrator", ["semi-implicit", "rk4", "explicit"])
def test_acrobot_zero_torque_energy_stays_bounded_except_for_explicit_euler(integrator):
    # from θ₁ = 1 rad at rest with no torque the frictionless pendulum keeps its energy
    env = Acrobot(1, integrator=integrator, max_steps=None)
    env.set_state(torch.tensor([[1.0, 0.0, 0.0, 0.0]], dtype=torch.float64))
    e0 = float(env.energy()[0])  # −10.6
    energies = []
    for _ in range(1000):
        env.step(torch.tensor([1]))
        energies.append(float(env.energy()[0]))
    drift = max(abs(e - e0) for e in energies)
    if integrator == "explicit":  # pumps energy in: the acrobot swings itself up
        assert max(energies) > e0 + 100
    else:  # measured: semi-implicit within ±2.6, RK4 −1.5 (its numerical damping)
        assert drift < 3.0, drift


def zero_torque_energy_rise(integrator: str, states: torch.Tensor, steps: int) -> torch.Tensor:
    """The largest rise of each state's energy above its start over ``steps`` free
    control steps, (n,)."""
    env = Acrobot(len(states), integrator=integrator, max_steps=None)
    env.set_state(states)
    start = env.energy().clone()
    rise = torch.full_like(start, -math.inf)
    free = torch.ones(len(states), dtype=torch.int64)  # action index 1: zero torque
    for _ in range(steps):
        env.step(free)
        rise = torch.maximum(rise, env.energy() - start)
    return rise


def test_the_default_integrator_never_gains_energy_over_long_free_swings():
    """Over 10⁴ control steps (twice the 5000-step episode cap) with zero torque: the
    default's energy never rises more than 0.5 above its start from θ₁ = 1 rad at rest,
    nor more than 5 from 100 random states (angles uniform, velocities within ±2 rad/s);
    semi-implicit and explicit Euler both gain far more (the reason RK4 is the default)."""
    g = torch.Generator().manual_seed(0)
    angles = (2 * torch.rand(100, 2, generator=g, dtype=torch.float64) - 1) * math.pi
    velocities = (2 * torch.rand(100, 2, generator=g, dtype=torch.float64) - 1) * 2.0
    states = torch.cat(
        [
            torch.tensor([[1.0, 0.0, 0.0, 0.0]], dtype=torch.float64),
            torch.cat([angles, velocities], -1),
        ]
    )
    assert Acrobot(1).integrator == "rk4"
    rise = zero_torque_energy_rise(Acrobot(1).integrator, states, 10_000)
    assert float(rise[0]) <= 0.5, float(rise[0])  # measured: −0.001
    assert float(rise[1:].max()) <= 5.0, float(rise[1:].max())  # measured: 0.59
    semi = zero_torque_energy_rise("semi-implicit", states, 10_000)
    assert float(semi[0]) > 10.0  # measured: 17.0, the tip can reach height 1 unpushed
    assert float(semi[1:].median()) > 5.0  # measured: median 12.5, up to 484
    explicit = zero_torque_energy_rise("explicit", states[:1], 1000)
    assert float(explicit[0]) > 100.0


def test_acrobot_default_integrator_and_thesis_angles():
    env = Acrobot(3, angle_convention="thesis")
    assert env.integrator == "rk4"
    assert torch.allclose(env.observation, torch.full((3, 2), math.pi, dtype=torch.float64))
    assert torch.equal(env.tip_height(), torch.full((3,), -2.0, dtype=torch.float64))
    for _ in range(10):
        env.step(torch.tensor([0, 1, 2]))
    assert float(env.full_state[1].abs().max()) < 1e-12  # no torque: stays hanging
    assert not torch.equal(env.full_state[0], env.full_state[2])
    env.height = -3.0  # goal shaping: any height is above -3
    assert bool(env.step(torch.tensor([1, 1, 1]))[2].all())


def test_modified_mountain_car_goal_needs_consecutive_steps_and_x_wraps():
    env = ModifiedMountainCar(1, goal_steps=3, observe="full")
    env.set_state(torch.tensor([[math.pi / 6, 0.0]], dtype=torch.float64))  # balanced on the peak
    outcomes = [bool(env.step(torch.tensor([1]))[2][0]) for _ in range(3)]
    assert outcomes == [False, False, True]
    env.reset()
    assert env.full_state[0].tolist() == [-math.pi / 6, 0.0]
    env.goal_steps = 5
    env.set_state(torch.tensor([[1.5, 5.0]], dtype=torch.float64))
    env.step(torch.tensor([2]))
    assert -math.pi / 6 <= float(env.full_state[0, 0]) < math.pi / 2


@pytest.mark.parametrize(
    "make",
    [
        lambda n, s: MountainCar(n, seed=s),
        lambda n, s: Acrobot(n, seed=s, start="gymnasium"),
        lambda n, s: ModifiedMountainCar(n, seed=s),
    ],
)
def test_batched_elements_equal_single_element_runs(make):
    B, steps = 4, 60
    batched = make(B, 7)
    singles = [make(1, 7 + b) for b in range(B)]
    actions = torch.from_numpy(np.random.default_rng(0).integers(0, 3, (steps, B)))
    for t in range(steps):
        out = batched.step(actions[t])
        for b, single in enumerate(singles):
            ref = single.step(actions[t, b : b + 1])
            assert torch.equal(out[0][b], ref[0][0]) and torch.equal(out[1][b], ref[1][0])
        if t % 20 == 19:  # reset some elements: their random streams advance alone
            mask = torch.tensor([True, False, True, False])
            batched.reset(mask)
            for b in (0, 2):
                singles[b].reset()
    for b, single in enumerate(singles):
        assert torch.equal(batched.full_state[b], single.full_state[0])


def test_masked_reset_touches_only_masked_elements():
    env = MountainCar(4, seed=0, observe="full")
    for _ in range(5):
        env.step(torch.tensor([2, 2, 0, 0]))
    before = env.full_state.clone()
    mask = torch.tensor([False, True, False, True])
    env.reset(mask)
    assert torch.equal(env.full_state[~mask], before[~mask])
    assert torch.equal(env.full_state[mask][:, 1], torch.zeros(2, dtype=torch.float64))
    assert env.steps.tolist() == [5, 0, 5, 0]


def test_truncation_after_max_steps():
    env = Acrobot(2, max_steps=3)
    flags = [env.step(torch.tensor([1, 1]))[3].tolist() for _ in range(3)]
    assert flags == [[False, False], [False, False], [True, True]]


def test_bad_actions_raise_clear_errors():
    env = MountainCar(3)
    with pytest.raises(ValueError, match=r"action indices must be in \[0, 3\)"):
        env.step(torch.tensor([0, 3, 1]))
    with pytest.raises(ValueError, match=r"action must have shape \(3,\)"):
        env.step(torch.tensor([0, 1]))
    with pytest.raises(ValueError, match="integer indices"):
        env.step(torch.tensor([0.0, 1.0, 2.0]))
    with pytest.raises(ValueError, match="action is on meta"):
        env.step(torch.zeros(3, dtype=torch.int64, device="meta"))
    with pytest.raises(TypeError, match=r"action must be a torch\.Tensor"):
        env.step([0, 1, 2])
    with pytest.raises(ValueError, match="num_envs"):
        MountainCar(0)
    with pytest.raises(ValueError, match="integrator"):
        MountainCar(1, integrator="rk45")
    with pytest.raises(ValueError, match=r"uint8 and bool tensors index as masks"):
        env.step(torch.tensor([1, 1, 1], dtype=torch.uint8))  # would act as a boolean mask
    with pytest.raises(ValueError, match="signed integer indices"):
        MountainCar(4).step(torch.tensor([0, 1, 2, 1], dtype=torch.uint8))
    obs_int32, *_ = MountainCar(3, seed=1).step(torch.tensor([0, 1, 2], dtype=torch.int32))
    obs_int64, *_ = MountainCar(3, seed=1).step(torch.tensor([0, 1, 2]))
    assert torch.equal(obs_int32, obs_int64)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: MountainCar(1, mass=0), "mass must be positive"),
        (lambda: MountainCar(1, dt=-0.1), "dt must be positive"),
        (lambda: MountainCar(1, friction=float("nan")), "friction must be a finite number"),
        (lambda: MountainCar(1, start_low=0.5, start_high=-1.0), "start_low must not exceed"),
        (lambda: ModifiedMountainCar(1, goal_low=0.7, goal_high=0.3), "goal_low must be below"),
        (lambda: Acrobot(1, dt=0.0), "dt must be positive"),
        (lambda: Acrobot(1, integrator="euler"), "integrator must be one of"),
        (lambda: MountainCar(1, dtype=torch.int64), "dtype must be a floating-point"),
    ],
)
def test_bad_constants_are_named(make, match):
    with pytest.raises((ValueError, TypeError), match=match):
        make()


def test_bad_states_and_masks_are_named():
    env = MountainCar(3)
    with pytest.raises(ValueError, match="finite"):
        env.set_state(torch.tensor([[0.0, float("nan")]] * 3, dtype=torch.float64))
    with pytest.raises(
        ValueError,
        match=r"mask must be a bool tensor of shape \(3,\), got torch\.float32 of shape \(3,\)",
    ):
        env.reset(torch.ones(3))
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="no usable CUDA device"):
            MountainCar(1, device="cuda")


def test_an_observation_mask_over_the_full_state_is_the_angles_only_acrobot():
    """Training through the mask equals training on the environment's own angles-only
    observation, goal shaping included (it sets the wrapped environment's attribute)."""
    from rl.critics import ESNCritic
    from rl.envs import ObservationMask
    from rl.schedules import PiecewiseConstant
    from rl.trainers import Exploration, FiniteHorizonTrainer

    def train(env):
        critic = ESNCritic(2, 30, observation_size=2, density=0.2, seed=0)
        trainer = FiniteHorizonTrainer(
            env,
            critic,
            Exploration(lambda s: 0.5, hold=3),
            horizon=20,
            window=2000,
            fit_every=500,
            ridge=1e-6,
            seed=0,
        )
        height = {"height": PiecewiseConstant.switched_at([-1.5, -1.0], [1000])}
        records = trainer.run(2000, (), height)
        return records, critic.readout.weight.detach().clone(), env.height

    masked = train(ObservationMask(Acrobot(2, observe="full", seed=4), keep=[0, 1]))
    angles = train(Acrobot(2, observe="angles", seed=4))
    assert torch.equal(masked[0], angles[0]) and int(masked[0].sum()) > 0
    assert torch.equal(masked[1], angles[1])
    assert masked[2] == angles[2] == -1.0


def test_an_observation_mask_refuses_bad_indices():
    from rl.envs import ObservationMask

    with pytest.raises(ValueError, match="keep must be distinct indices into the 4"):
        ObservationMask(Acrobot(1, observe="full"), keep=[0, 4])


def test_acrobot_accelerations_match_gymnasium_dsdt():
    """The in-place form of Sutton & Barto's equations against Gymnasium's own ``_dsdt``."""
    from gymnasium.envs.classic_control.acrobot import AcrobotEnv

    reference = AcrobotEnv()
    env = Acrobot(64)
    g = torch.Generator().manual_seed(5)
    state = torch.rand(64, 4, generator=g, dtype=torch.float64) * 8 - 4
    torque = torch.randint(-1, 2, (64,), generator=g).double()
    a1, a2 = env.accelerations(*state.unbind(-1), torque)
    for b in range(64):
        expected = reference._dsdt(np.append(state[b].numpy(), torque[b].item()))
        np.testing.assert_allclose(
            [a1[b].item(), a2[b].item()], expected[2:4], rtol=1e-12, atol=1e-12
        )
