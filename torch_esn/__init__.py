"""torch_esn: differentiable, batched echo state networks for PyTorch."""

from . import checks, metrics, threads
from ._native import NativeStatus
from ._native import status as native_status
from .classification import SequenceClassifier
from .deep import DeepReservoir
from .esn import ESN, ClosedLoopState
from .features import DelayEmbedding, EchoStateGate, EmbellishedState, GateFunction, delay_embed
from .gates import GaussianMixtureGate, KMeansGate
from .mixture import MixtureOfReadouts
from .online import LMSReadout, RLSReadout
from .operator import StepOperator
from .readout import Readout, ReadoutProtocol
from .reservoir import Reservoir
from .statistics import RidgeStatistics
from .stores import PackedGram
from .weights import sparse_random, spectral_radius_of
from .windowed import DecayingStatistics, WindowedStatistics

__all__ = [
    "ESN",
    "ClosedLoopState",
    "DecayingStatistics",
    "DeepReservoir",
    "DelayEmbedding",
    "EchoStateGate",
    "EmbellishedState",
    "GateFunction",
    "GaussianMixtureGate",
    "KMeansGate",
    "LMSReadout",
    "MixtureOfReadouts",
    "NativeStatus",
    "PackedGram",
    "RLSReadout",
    "Readout",
    "ReadoutProtocol",
    "Reservoir",
    "RidgeStatistics",
    "SequenceClassifier",
    "StepOperator",
    "WindowedStatistics",
    "checks",
    "delay_embed",
    "metrics",
    "native_status",
    "sparse_random",
    "spectral_radius_of",
    "threads",
]
__version__ = "0.2.0"
