r"""Hyperparameters tuned by gradient through the closed-form readout.

With the readout fitted in closed form, a validation loss is a differentiable function of
the spectral radius α, leak rate λ, input scale σ_in, input bias b and ridge β — through the
states and through the ridge solve — so its gradient, for E instances at once, is one
backward pass (Jaeger, Lukoševičius, Popovici & Siewert 2007 tuned leaky ESNs' α, λ and
input scalings by stochastic gradient descent). How smooth it is depends on the task: the
search guide's "What a descent reaches" has the measurements::

    from torch_esn import Reservoir
    from torch_esn.tune import Hyperparameters, descend, forecast_loss

    reservoir = Reservoir(1, 200, input_bias=1.0, instances=8, seed=0, dtype=torch.float64)
    hyper = Hyperparameters(8, spectral_radius=0.9, leak_rate=0.5, input_scale=0.5)
    result = descend(
        lambda h: forecast_loss(reservoir, h, series, train=3000, washout=500),
        hyper, steps=100, lr=0.02,
    )
    result.best  # one dict of the five hyperparameters per instance

:class:`Hyperparameters` holds the per-instance values and their boxes; :mod:`.losses`
holds the losses (one-step readout, closed-loop forecast); :func:`descend` runs projected
Adam; :func:`search_and_refine` lets a TPE search propose and the gradient refine.
"""

from .descent import TuneResult, descend, search_and_refine
from .hyperparameters import BOUNDS, LOG_SCALED, TUNABLE, Hyperparameters
from .losses import TunedUpdate, forecast_loss, harvest, readout_loss, ridge_readout

__all__ = [
    "BOUNDS",
    "LOG_SCALED",
    "TUNABLE",
    "Hyperparameters",
    "TuneResult",
    "TunedUpdate",
    "descend",
    "forecast_loss",
    "harvest",
    "readout_loss",
    "ridge_readout",
    "search_and_refine",
]
