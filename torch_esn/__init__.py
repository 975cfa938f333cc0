"""torch_esn: differentiable, batched echo state networks for PyTorch."""

from . import metrics
from .esn import ESN
from .features import EmbellishedState
from .mixture import GaussianMixtureGate, KMeansGate, MixtureOfReadouts, delay_embed
from .readout import Readout
from .reservoir import Reservoir
from .statistics import RidgeStatistics, WindowedStatistics
from .weights import sparse_random, spectral_radius

__all__ = [
    "ESN",
    "EmbellishedState",
    "GaussianMixtureGate",
    "KMeansGate",
    "MixtureOfReadouts",
    "Readout",
    "Reservoir",
    "RidgeStatistics",
    "WindowedStatistics",
    "delay_embed",
    "metrics",
    "sparse_random",
    "spectral_radius",
]
__version__ = "0.1.0"
