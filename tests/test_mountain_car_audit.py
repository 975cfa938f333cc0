"""The frozen-policy audit against rollouts it does not share code with."""

import torch

from experiments.mountain_car_audit import audit
from experiments.mountain_car_policies import continuing_ept
from rl.envs import MountainCar
from rl.optimal import value_iteration


class ActsAs:
    """A critic whose Q is one-hot on ``policy``'s action at the environment's true state."""

    def __init__(self, env, policy):
        self.env, self.policy, self.resets = env, policy, 0

    def q_values(self, obs):
        return torch.nn.functional.one_hot(self.policy(self.env.full_state), 3).double()

    def commit(self, action):
        pass

    def reset(self, mask=None, obs=None):
        self.resets += 1


def test_an_oracle_agrees_everywhere_and_scores_the_optimal_policys_ept():
    optimum = value_iteration(MountainCar(1), 60, 60)
    env = MountainCar(4, seed=3, observe="position")
    r = audit(ActsAs(env, optimum.policy), env, optimum.policy, 400)
    assert r["agreement"] == 1.0 and r["first_push"] == 1.0
    # the same policy through the ceilings' own loop (ε = 0: no exploration drawn)
    assert r["ept"] == continuing_ept(optimum.policy, 4, 400, 0.0, 5, seed=3)
    seen = torch.tensor(r["first_push_by_start"])
    assert len(seen) == 17 and bool((seen[~seen.isnan()] == 1).all())


def test_agreement_of_a_constant_policy_is_the_optimal_policys_share_of_its_states():
    optimum = value_iteration(MountainCar(1), 60, 60)

    def push_right(state):
        return torch.full((len(state),), 2, dtype=torch.int64)

    env = MountainCar(3, seed=5, observe="position")
    r = audit(ActsAs(env, push_right), env, optimum.policy, 300)
    # replay: the same starts and actions, counting by hand
    env = MountainCar(3, seed=5, observe="position")
    env.reset()
    same = firsts = first_same = 0
    first = torch.ones(3, dtype=torch.bool)
    for _ in range(300):
        right = optimum.policy(env.full_state) == 2
        same += int(right.sum())
        first_same += int((right & first).sum())
        firsts += int(first.sum())
        _, _, terminated, truncated, _ = env.step(push_right(env.full_state))
        first = terminated | truncated
        env.reset(first)
    assert r["agreement"] == same / 900
    assert r["first_push"] == first_same / firsts
