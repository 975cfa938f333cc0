import pytest
import torch

torchrl = pytest.importorskip("torchrl")

from torchrl.envs import CatTensors, Compose, GymEnv, SerialEnv, TransformedEnv  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from rl.wrappers.torchrl import EchoStateTransform  # noqa: E402

from .memory_reference import reference_reservoir  # noqa: E402

try:
    from torchrl.collectors import Collector
except ImportError:  # torchrl before 0.15
    from torchrl.collectors import SyncDataCollector as Collector


def test_the_transform_matches_a_hand_loop_and_restarts_at_episode_ends():
    base = GymEnv("CartPole-v1")
    transform = EchoStateTransform.for_env(base, 16, previous_action=True, dtype=torch.float64)
    env = TransformedEnv(base, transform)
    env.set_seed(0)
    rollout = env.rollout(200, break_when_any_done=False)  # resets inside, TorchRL's way
    memory, res = transform.memory, reference_reservoir(transform.memory)
    h = None
    obs, states = rollout["observation"], rollout["echo_state"]
    actions, done = rollout["action"], rollout["next", "done"].squeeze(-1)
    assert done.sum() >= 1
    for t in range(len(obs)):
        starts = t == 0 or bool(done[t - 1])
        u = (obs[t].double() - memory.center) / memory.scale
        a = torch.zeros(2, dtype=torch.float64) if starts else actions[t - 1].double()
        if starts:
            h = torch.zeros(1, 16, dtype=torch.float64)
        h = res.step(torch.cat([u, a]).unsqueeze(0), h)
        torch.testing.assert_close(states[t], h[0], rtol=0, atol=1e-12)
    check_env_specs(env)


def test_a_partial_reset_keeps_the_other_elements_echo_states():
    base = SerialEnv(2, lambda: GymEnv("CartPole-v1"))
    transform = EchoStateTransform.for_env(base, 12)
    env = TransformedEnv(base, transform)
    td = env.reset()
    td = env.step(env.rand_action(td))
    td = torchrl.envs.utils.step_mdp(td)
    before = td["echo_state"].clone()
    td["_reset"] = torch.tensor([[True], [False]])
    after = env.reset(td)
    torch.testing.assert_close(after["echo_state"][1], before[1], rtol=0, atol=0)
    start = transform.memory.start(after["observation"][:1])
    torch.testing.assert_close(after["echo_state"][0], start[0], rtol=0, atol=0)


def test_a_collector_runs_a_policy_on_the_observation_and_its_echo_state():
    from tensordict.nn import TensorDictModule
    from torchrl.modules import MLP, ProbabilisticActor
    from torchrl.modules.distributions import OneHotCategorical

    base = GymEnv("CartPole-v1")
    env = TransformedEnv(
        base,
        Compose(
            EchoStateTransform.for_env(base, 24),
            CatTensors(["observation", "echo_state"], "memory_observation", del_keys=False),
        ),
    )
    net = TensorDictModule(
        MLP(in_features=28, out_features=2, num_cells=[16]), ["memory_observation"], ["logits"]
    )
    policy = ProbabilisticActor(
        net, in_keys=["logits"], spec=env.action_spec, distribution_class=OneHotCategorical
    )
    collector = Collector(env, policy, frames_per_batch=64, total_frames=128)
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2
    assert batches[0]["memory_observation"].shape == (64, 28)
    assert torch.isfinite(batches[1]["next", "echo_state"]).all()


def test_the_transform_refuses_half_an_action_setting():
    with pytest.raises(ValueError, match="give action_key and a positive action_size together"):
        EchoStateTransform(4, 10, action_key="action")
