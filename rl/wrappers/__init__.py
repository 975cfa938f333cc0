"""Reservoir memory for the RL libraries people use: an echo state appended to each
observation of a Gymnasium environment (one or a vector of them), so any algorithm gets
memory without backpropagation through time. The TorchRL transform is
:mod:`rl.wrappers.torchrl` (the ``torchrl`` extra)."""

from .gym import (
    VELOCITY_INDICES,
    ActionEncoding,
    EchoStateObservation,
    MaskVelocity,
    VectorEchoStateObservation,
    input_normalisation,
)
from .memory import MEMORY_RESERVOIR, EchoStateMemory

__all__ = [
    "MEMORY_RESERVOIR",
    "VELOCITY_INDICES",
    "ActionEncoding",
    "EchoStateMemory",
    "EchoStateObservation",
    "MaskVelocity",
    "VectorEchoStateObservation",
    "input_normalisation",
]
