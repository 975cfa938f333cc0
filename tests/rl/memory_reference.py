import torch

from torch_esn import Reservoir


def reference_reservoir(memory) -> Reservoir:
    """A reservoir built directly with an EchoStateMemory's settings (the defaults, float64),
    the independent reference the wrappers' echo states are checked against."""
    return Reservoir(
        memory.observation_size + memory.action_size,
        memory.hidden_size,
        spectral_radius=0.9,
        density=0.1,
        distribution="uniform",
        input_scale=1.0,
        leak_rate=0.5,
        input_bias=0.2,
        seed=0,
        dtype=torch.float64,
    )
