r"""Validation losses that are differentiable functions of a reservoir's hyperparameters.

Each runs the reservoir's fixed random bases (its :attr:`~torch_esn.Reservoir.recurrent_basis`
and :attr:`~torch_esn.Reservoir.input_basis`) under the hyperparameters of a
:class:`Hyperparameters`, fits the ridge readout in closed form,

.. math:: C(\theta) = \big(Z^\top Z + \beta D\big)^{-1} Z^\top Y,\qquad Z = Z(\alpha, \lambda,
          \sigma_{in}, b),

(D the identity with a zero for the bias feature, float64: the problem
:meth:`~torch_esn.RidgeStatistics.solve` solves, here on centred rows) and scores it on
held-out data, so the loss — per setting, (E,) — has a gradient in
θ = (α, λ, σ_in, b, β) through the states and the solve. A reservoir of E·R instances
evaluates each of the E settings on R random draws (instance e·R + r runs setting e), and
the loss of a setting is the mean over its draws: settings that suit one draw only are not
rewarded. ``truncation=k`` cuts the backward pass through the states every k steps
(truncated backpropagation through time); None keeps the whole history.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .. import checks
from ..features import EmbellishedState
from ..reservoir import Reservoir
from .hyperparameters import Hyperparameters
from .recurrence import RecurrentProducts, recurrence


@dataclass
class TunedUpdate:
    r"""The reservoir's update under a :class:`Hyperparameters`' values, on the graph:

    .. math:: x' = (1 - a\lambda)\,x
                   + \lambda\tanh\big(\alpha\,W_0 x + \sigma_{in}(V u + b\,v_b)\big)

    with the reservoir's fixed unit-radius :math:`W_0` and input basis :math:`[V, v_b]`.
    α multiplies the product :math:`W_0 x` rather than :math:`W_0`, so the backward pass
    needs no (E, N, N) weight gradient per step: it costs about what the forward does.

    Attributes: products :math:`W_0 x` and :math:`W_0^\top x`
    (:class:`~torch_esn.tune.recurrence.RecurrentProducts`, sparse where that is cheaper);
    input_t (E, M, N) :math:`V^\top`; bias_column (E, 1, N) :math:`v_b^\top`; radius, scale,
    bias, retention, leak (E, 1, 1).
    """

    products: RecurrentProducts
    input_t: torch.Tensor
    bias_column: torch.Tensor
    radius: torch.Tensor
    scale: torch.Tensor
    bias: torch.Tensor
    retention: torch.Tensor
    leak: torch.Tensor

    @classmethod
    def of(cls, reservoir: Reservoir, hyper: Hyperparameters) -> TunedUpdate:
        repeats = checked_repeats(reservoir, hyper)
        if reservoir.feedback_size:
            raise ValueError("reservoirs with output feedback are not supported for tuning")
        if reservoir.input_bias is None:
            raise ValueError(
                "the reservoir has no bias input: build it with input_bias=<any value> so "
                "the bias has input weights to scale"
            )
        like = dict(device=reservoir.device, dtype=reservoir.dtype)
        v = {
            name: t.to(**like).repeat_interleave(repeats)[:, None, None]
            for name, t in hyper.values().items()
        }
        decay = reservoir.decay.to(**like)[:, None, None]
        highest = hyper.bounds["leak_rate"][1]
        if "leak_rate" in hyper.frozen:
            highest = float(hyper.leak_rate.max())
        if float(decay.max()) * highest > 1:  # refused before a descent, not during one
            raise ValueError(
                f"the reservoir's decay {float(decay.max()):g} times bounds['leak_rate'] high "
                f"{highest:g} exceeds 1 (the retention 1 − aλ must stay ≥ 0): lower the bound "
                f"to {1 / float(decay.max()):g}"
            )
        M = reservoir.input_size
        return cls(
            products=RecurrentProducts(reservoir.recurrent_basis),
            input_t=reservoir.input_basis[..., :M].mT,
            bias_column=reservoir.input_basis[..., M:].mT,
            radius=v["spectral_radius"],
            scale=v["input_scale"],
            bias=v["input_bias"],
            retention=1.0 - decay * v["leak_rate"],
            leak=v["leak_rate"],
        )

    @property
    def hidden_size(self) -> int:
        return self.products.hidden_size

    def drive(self, u: torch.Tensor) -> torch.Tensor:
        """σ_in (V u + b v_b) for rows (E, R, M) → (E, R, N)."""
        return self.scale * torch.baddbmm(self.bias * self.bias_column, u, self.input_t)

    def advance(self, h: torch.Tensor, drive: torch.Tensor) -> torch.Tensor:
        """x' from states (E, k, N) and their drives (E, k, N)."""
        activation = torch.addcmul(drive, self.radius, self.products.rows(h))
        return self.retention * h + self.leak * torch.tanh(activation)

    def step(self, u: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """One update of (E, k, ·) rows: u (E, k, M), h (E, k, N) → (E, k, N)."""
        return self.advance(h, self.drive(u))


def checked_repeats(reservoir: Reservoir, hyper: Hyperparameters) -> int:
    """R, the reservoirs per setting: the reservoir's E·R instances are setting-major
    (instance e·R + r runs setting e on its r-th draw)."""
    E, instances = hyper.instances, reservoir.instances
    if instances % E:
        raise ValueError(
            f"the reservoir's {instances} instances are not a multiple of hyper's {E} "
            "settings (instance e·R + r runs setting e)"
        )
    return instances // E


def ridge_per_instance(reservoir: Reservoir, hyper: Hyperparameters) -> torch.Tensor:
    """The ridge of each of the reservoir's E·R instances, (E·R,)."""
    return hyper.value("ridge").repeat_interleave(checked_repeats(reservoir, hyper))


def harvest(
    update: TunedUpdate,
    u: torch.Tensor,
    h0: torch.Tensor | None = None,
    *,
    truncation: int | None = None,
) -> torch.Tensor:
    """States x(1..T) (E, T, N) for inputs u (E, T, M) from h0 (E, N) (zeros), the
    gradient through the state cut every ``truncation`` steps (None: never); the T steps
    are one autograd node (:func:`~torch_esn.tune.recurrence.recurrence`)."""
    E = update.products.instances
    if u.ndim != 3 or u.shape[0] != E:
        raise ValueError(
            f"u must be (E, T, M) with one sequence per instance (E = {E}), got shape "
            f"{tuple(u.shape)}"
        )
    if h0 is None:
        h0 = u.new_zeros(E, update.hidden_size)
    coefficients = (c.view(E, 1) for c in (update.radius, update.retention, update.leak))
    return recurrence(update.drive(u), *coefficients, h0, update.products, truncation)


def ridge_readout(z: torch.Tensor, y: torch.Tensor, ridge: torch.Tensor) -> torch.Tensor:
    r"""Coefficients (E, F + 1, O), bias row last, of rows z (E, R, F) → y (E, R, O) at
    ridge β (E,), the bias unpenalised; differentiable in all three (float64).

    Solved on centred rows — :math:`C = (Z_c^\top Z_c + \beta I)^{-1} Z_c^\top Y_c`,
    bias :math:`\bar y - C^\top \bar z` — the same solution as the bordered system with a
    zero penalty on the bias, but positive definite for any β > 0. By Cholesky, or by LU
    (``torch.linalg.solve``) where rounding leaves a system with a tiny β not positive
    definite."""
    z, y = z.double(), y.double()
    z_mean, y_mean = z.mean(1, keepdim=True), y.mean(1, keepdim=True)
    zc, yc = z - z_mean, y - y_mean
    eye = torch.eye(z.shape[-1], dtype=z.dtype, device=z.device)
    system = zc.mT @ zc + ridge.double()[:, None, None] * eye
    factor, info = torch.linalg.cholesky_ex(system)
    if bool((info == 0).all()):
        weights = torch.cholesky_solve(zc.mT @ yc, factor)
    else:
        weights = torch.linalg.solve(system, zc.mT @ yc)
    bias = y_mean - z_mean @ weights
    return torch.cat([weights, bias], 1)


def predict(features: torch.Tensor, coefficients: torch.Tensor) -> torch.Tensor:
    """ŷ = Cᵀ[z, 1] for features (E, R, F) and coefficients (E, F + 1, O) → (E, R, O)."""
    c = coefficients.to(features.dtype)
    return torch.baddbmm(c[:, -1:], features, c[:, :-1])


def readout_loss(
    reservoir: Reservoir,
    hyper: Hyperparameters,
    train: tuple[torch.Tensor, torch.Tensor],
    validation: tuple[torch.Tensor, torch.Tensor],
    *,
    washout: int = 0,
    features: EmbellishedState | None = None,
    truncation: int | None = None,
) -> torch.Tensor:
    r"""Validation NMSE (E,) of a one-step readout, e.g. NARMA-10.

    ``train`` and ``validation`` are (inputs (T, M), targets (T, O)) pairs, one sequence
    shared by every instance; the validation states continue from the last training state.
    The readout is fitted on training rows ``washout:`` and scored by
    :math:`\overline{(\hat y - y)^2} / \mathrm{var}(y)` on every validation row.
    """
    (u, y), (u_val, y_val) = _pair("train", train), _pair("validation", validation)
    for name, inputs in (("train", u), ("validation", u_val)):
        if inputs.shape[1] != reservoir.input_size:
            raise ValueError(
                f"{name} inputs have {inputs.shape[1]} channels but the reservoir takes "
                f"{reservoir.input_size}"
            )
    if y.shape[1] != y_val.shape[1]:
        raise ValueError(
            f"train targets have {y.shape[1]} columns but validation targets {y_val.shape[1]}"
        )
    if y_val.shape[0] < 2 or not bool((y_val.double().var(0) > 0).all()):
        raise ValueError("validation targets need at least 2 rows and a spread in every column")
    u, y, u_val, y_val = (t.to(device=reservoir.device) for t in (u, y, u_val, y_val))
    features = features or EmbellishedState()
    update = TunedUpdate.of(reservoir, hyper)
    E = reservoir.instances
    inputs = torch.cat([u, u_val]).to(reservoir.dtype).expand(E, -1, -1)
    states = harvest(update, inputs, truncation=truncation)
    z = features(inputs, states)
    T = u.shape[0]
    if not 0 <= washout < T:
        raise ValueError(f"washout must lie in [0, {T}) (the training length), got {washout}")
    targets = y.to(reservoir.dtype).expand(E, -1, -1)
    coefficients = ridge_readout(
        z[:, washout:T], targets[:, washout:], ridge_per_instance(reservoir, hyper)
    )
    error = predict(z[:, T:], coefficients) - y_val.to(z)
    nmse = error.square().mean((1, 2)) / y_val.double().var()
    return nmse.view(hyper.instances, -1).mean(1)


def forecast_loss(
    reservoir: Reservoir,
    hyper: Hyperparameters,
    series: torch.Tensor,
    *,
    train: int,
    washout: int = 0,
    starts: int = 20,
    horizon: int = 84,
    at: torch.Tensor | None = None,
    score: str = "every",
    features: EmbellishedState | None = None,
    truncation: int | None = None,
) -> torch.Tensor:
    r"""Closed-loop validation NMSE (E,) of a one-step-ahead predictor of ``series`` (T, F).

    The reservoir is driven by the series (teacher forcing) throughout; the readout is
    fitted to predict s(t + 1) from the state after s(t) on steps ``washout`` to ``train``;
    then from ``starts`` states evenly spaced in the rest (or from the states after s(t) for
    the steps t in ``at``, each in [train, T − horizon − 1]) it runs ``horizon`` steps on its
    own predictions (E·starts loops at once), scored by
    :math:`\overline{(\hat s - s)^2} / \mathrm{var}(s)` over every start and step
    (``score="every"``) or over every start at the last step only (``score="last"``: the
    error NRMSE84 squares, Jaeger & Haas 2004).
    """
    series = checks.tensor("series", series, ndim=2).to(device=reservoir.device)
    T, F = series.shape
    if not bool((series.double().var(0) > 0).all()):
        raise ValueError("series must vary in every channel (its variance normalises the loss)")
    if reservoir.input_size != F:
        raise ValueError(f"series has {F} channels but the reservoir takes {reservoir.input_size}")
    checks.positive_int("starts", starts)
    checks.positive_int("horizon", horizon)
    if score not in ("every", "last"):
        raise ValueError(f"score must be 'every' or 'last', got {score!r}")
    if not 0 <= washout < train or train + horizon >= T:
        raise ValueError(
            f"need 0 ≤ washout < train and train + horizon < len(series) = {T}, got "
            f"washout={washout}, train={train}, horizon={horizon}"
        )
    if at is not None:
        at = torch.as_tensor(at, dtype=torch.int64, device=series.device)
        if at.ndim != 1 or len(at) == 0 or bool((at < train).any() | (at > T - horizon - 1).any()):
            raise ValueError(
                f"at must be a non-empty 1-d set of steps in [{train}, {T - horizon - 1}] "
                f"(train to len(series) − horizon − 1), got {checks.short(at)}"
            )
    features = features or EmbellishedState()
    update = TunedUpdate.of(reservoir, hyper)
    E = reservoir.instances
    series = series.to(reservoir.dtype)
    inputs = series[: T - horizon].expand(E, -1, -1)  # the last start needs horizon more
    states = harvest(update, inputs, truncation=truncation)
    z = features(inputs, states)
    targets = series[1 : train + 1].expand(E, -1, -1)
    coefficients = ridge_readout(
        z[:, washout:train], targets[:, washout:], ridge_per_instance(reservoir, hyper)
    )

    if at is None:
        at = torch.linspace(train, T - horizon - 1, starts, device=series.device).long()
    u, h = inputs[:, at], states[:, at]  # (E, starts, ·): the state after s(at)
    predictions = []
    for _ in range(horizon):
        u = predict(features(u, h), coefficients)
        predictions.append(u)
        h = update.step(u, h)
    forecast = torch.stack(predictions, 2)  # (E, starts, horizon, F)
    truth = series[at[:, None] + torch.arange(1, horizon + 1, device=series.device)]
    if score == "last":
        forecast, truth = forecast[:, :, -1:], truth[:, -1:]
    error = (forecast - truth).square().mean((1, 2, 3))
    nmse = error / series.double().var()
    return nmse.view(hyper.instances, -1).mean(1)


def _pair(name, pair) -> tuple[torch.Tensor, torch.Tensor]:
    try:
        u, y = pair
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an (inputs, targets) pair") from None
    u = checks.tensor(f"{name} inputs", u, ndim=2)
    y = checks.tensor(f"{name} targets", y, ndim=2)
    if u.shape[0] != y.shape[0]:
        raise ValueError(f"{name} inputs have {u.shape[0]} rows but its targets {y.shape[0]}")
    return u, y
