"""MixtureCritic: an ESN critic whose readout is a mixture of K readouts, gated on the echo
state, on the echo state and the last Q value (thesis ch. 7.3, proposed there, built
here) or on a delay embedding of the observation."""

from __future__ import annotations

import torch

from torch_esn import GaussianMixtureGate, KMeansGate, MixtureOfReadouts
from torch_esn.checks import all_finite

from ..streams import StreamRNG
from ._common import first_observation, trial_mask
from .echo import EchoStateFeatures
from .protocol import StatisticsLayout

GATE_INPUTS = ("echo", "echo+q", "delay", "difference")
EMBEDDINGS = ("delay", "difference")  # gate inputs that keep earlier observations
GATES = ("kmeans", "gaussian-mixture")


class MixtureCritic(EchoStateFeatures):
    r"""An ESN critic with K readouts per trial, one per region of its echo space.

    A gate (one per trial) assigns every candidate next state to a component k; Q is that
    component's readout,

    .. math:: Q(s, a) = w_{k}^\top z + c_{k}, \qquad k = \arg\min_j \|g(z) - \mu_j\|,

    for the K-means gate (``gate="kmeans"``, :class:`torch_esn.KMeansGate`), or
    k = argmax_j π_j N(g; μ_j, diag σ_j²), the most responsible component of a diagonal
    Gaussian mixture fitted by EM from the K-means partition (``gate="gaussian-mixture"``,
    :class:`torch_esn.GaussianMixtureGate`). The gate vector g, standardised per trial and
    dimension, is the echo state x (``gate_input="echo"``); x and the Q of the previously
    chosen action (``"echo+q"``: ch. 7.3's trajectory knowledge, which enters the gating
    without being fed back into the reservoir); or the delay embedding
    (s_t, s_{t−1}, …, s_{t−d+1}) of the observation (``"delay"``, d = ``delay``, d·M
    values: for a position-only observation, a stand-in for the hidden state the Q function
    is piecewise in; at an episode's start the earlier observations are its first); or its
    differences (s_t, s_t − s_{t−1}, …, s_{t−d+2} − s_{t−d+1}) (``"difference"``: the same
    information, but standardised per dimension the position and its change weigh alike,
    where s_t and s_{t−1}, nearly equal, would make K-means split by position alone). Each
    component is fitted by its trainer on the rows its gate assigned to it
    (:class:`~rl.trainers.FiniteHorizonTrainer`: one set of window statistics per
    component). With K = 1 it is the plain critic exactly.

    The gate is fitted on the first block of rows a trainer fits (the first ``fit_every``
    steps, mostly exploration) and kept, so that every row in the trainer's window was
    assigned by the same gate. ``refit_gate_every=n`` refits it on the current block every
    n fits instead, and the trainer then restarts its window from that block (the older
    statistics belong to the old partition); ``gate_refits=r`` stops after r refits, so
    that after the last one the window fills again under one gate for good. "echo+q" needs
    refits: at the first fit every Q is still 0, so that first gate cannot tell rows apart
    by Q.

    The echo state is :class:`~rl.critics.echo.EchoStateFeatures`'; the gate and the K
    readouts are the core's :class:`torch_esn.MixtureOfReadouts` (``mixture``: its
    ``gate`` and its ``experts``, readout instance b·K + k being component k of trial b),
    evaluated here with a hard gate. Train the mixture with
    :class:`~rl.trainers.FiniteHorizonTrainer` or :class:`~rl.trainers.LSTDTrainer` (one
    coupled system of K·F' unknowns per trial; ``shrinkage`` is the finite-horizon fit's
    only): it implements :class:`~rl.critics.GatedCritic`, not
    :class:`~rl.critics.TDCritic`.

    Args:
        num_trials: B. hidden_size: N. components: K. gate_input: ``"echo"``,
            ``"echo+q"``, ``"delay"`` or ``"difference"``. delay: d ≥ 2, the embedding's
            length (``"delay"``, ``"difference"``).
        gate: ``"kmeans"`` or ``"gaussian-mixture"``.
        refit_gate_every: fits between gate refits (None: never).
        gate_refits: the most refits (None: every ``refit_gate_every`` fits for good).
        shrinkage: λ of the shrinkage towards the global readout (None: none).
        the rest: :class:`~rl.critics.echo.EchoStateFeatures`' (``seed`` also keys trial
            b's gate draws by seed + b).
    """

    def __init__(
        self,
        num_trials: int,
        hidden_size: int = 100,
        *,
        components: int = 2,
        gate_input: str = "echo",
        delay: int = 2,
        gate: str = "kmeans",
        refit_gate_every: int | None = None,
        gate_refits: int | None = None,
        shrinkage: float | None = None,
        **kwargs,
    ) -> None:
        if isinstance(components, bool) or not isinstance(components, int) or components < 1:
            raise ValueError(f"components must be a positive integer, got {components!r}")
        if gate_input not in GATE_INPUTS:
            raise ValueError(f"gate_input must be one of {list(GATE_INPUTS)}, got {gate_input!r}")
        if gate_input in EMBEDDINGS and (
            isinstance(delay, bool) or not isinstance(delay, int) or delay < 2
        ):
            raise ValueError(f"delay must be an integer of at least 2, got {delay!r}")
        if gate not in GATES:
            raise ValueError(f"gate must be one of {list(GATES)}, got {gate!r}")
        if refit_gate_every is not None and (
            isinstance(refit_gate_every, bool)
            or not isinstance(refit_gate_every, int)
            or refit_gate_every < 1
        ):
            raise ValueError(
                f"refit_gate_every must be a positive integer or None, got {refit_gate_every!r}"
            )
        if gate_refits is not None and (
            isinstance(gate_refits, bool) or not isinstance(gate_refits, int) or gate_refits < 1
        ):
            raise ValueError(f"gate_refits must be a positive integer or None, got {gate_refits!r}")
        if gate_refits is not None and refit_gate_every is None:
            raise ValueError("gate_refits needs refit_gate_every (the fits between refits)")
        if shrinkage is not None and not (
            isinstance(shrinkage, int | float) and not isinstance(shrinkage, bool) and shrinkage > 0
        ):
            raise ValueError(f"shrinkage must be a positive number or None, got {shrinkage!r}")
        super().__init__(num_trials, hidden_size, **kwargs)
        seed = kwargs.get("seed")
        if seed is not None and not isinstance(seed, int):
            raise ValueError(f"a MixtureCritic needs an int seed (or None), got {seed!r}")
        self.components, self.gate_input, self.shrinkage = components, gate_input, shrinkage
        self.refit_gate_every, self.delay, self.gate_kind = refit_gate_every, delay, gate
        self.gate_refits = gate_refits
        self.statistics_layout = StatisticsLayout(components=components)
        like = self.h
        M = self.observation_size
        width = (
            hidden_size + (gate_input == "echo+q") if gate_input not in EMBEDDINGS else delay * M
        )
        # what a row's gate vector needs beyond its features z: the previous Q, or the
        # d − 1 earlier observations (most recent first)
        self.gate_extra_size = (delay - 1) * M if gate_input in EMBEDDINGS else 1
        new = dict(instances=num_trials, dtype=like.dtype, device=like.device)
        gate_module = (
            KMeansGate(components, width, **new)
            if gate == "kmeans"
            else GaussianMixtureGate(components, width, covariance="diag", **new)
        )
        self.mixture = MixtureOfReadouts(
            gate_module, self.num_features, 1, dtype=like.dtype, device=like.device
        )
        self.register_buffer("gate_center", like.new_zeros(num_trials, width))
        self.register_buffer("gate_scale", like.new_ones(num_trials, width))
        self.register_buffer("last_q", like.new_zeros(num_trials))
        embedded = (delay - 1) * M if gate_input in EMBEDDINGS else 0
        self.register_buffer("history", like.new_zeros(num_trials, embedded))
        self.register_buffer("fits_since_gate", torch.zeros((), dtype=torch.int64))
        self.register_buffer("gate_fits", torch.zeros((), dtype=torch.int64))
        # trial b's gate draws are keyed by seed + b, as its reservoir is: batched = single;
        # a buffer, so a checkpoint of a seedless critic resumes with the same draws
        gate_seed = int(torch.randint(0, 2**40, ())) if seed is None else seed
        self.register_buffer("gate_seed", torch.tensor(gate_seed, dtype=torch.int64))
        self.chosen_component = torch.zeros(num_trials, dtype=torch.int64, device=like.device)
        self.chosen_gate_extra = like.new_zeros(num_trials, self.gate_extra_size)
        self._obs_columns = slice(0, M)  # s in z = [u, x, u², x²], u = (s, a, b)
        self._labels: torch.Tensor | None = None
        self._q: torch.Tensor | None = None

    @property
    def readout(self):
        """The K readouts of every trial, one :class:`torch_esn.Readout` of B·K instances
        (instance b·K + k: component k of trial b)."""
        return self.mixture.experts

    @property
    def gate(self):
        """Every trial's gate (:class:`torch_esn.KMeansGate` or
        :class:`torch_esn.GaussianMixtureGate`, B instances)."""
        return self.mixture.gate

    # ------------------------------------------------------------------ gating
    def gate_extra(self) -> torch.Tensor:
        """What the next step's gate vectors take beside z, (B, E): the previous Q (B, 1),
        or the d − 1 earlier observations (B, (d − 1)·M) for ``"delay"`` and
        ``"difference"``."""
        return self.history if self.gate_input in EMBEDDINGS else self.last_q.unsqueeze(-1)

    def gate_vectors(self, z: torch.Tensor, extra: torch.Tensor) -> torch.Tensor:
        """g(z) before standardisation, (B, …, D), for features z (B, …, F) and their
        :meth:`gate_extra` (B, …, E)."""
        if self.gate_input in EMBEDDINGS:
            embedding = torch.cat([z[..., self._obs_columns], extra.to(z)], -1)
            if self.gate_input == "delay":
                return embedding
            M = self.observation_size
            return torch.cat([embedding[..., :M], embedding[..., :-M] - embedding[..., M:]], -1)
        x = z[..., self.state_columns]
        if self.gate_input == "echo":
            return x
        return torch.cat([x, extra.to(x)], -1)

    def components_of(self, z: torch.Tensor, extra: torch.Tensor) -> torch.Tensor:
        """The component of each row, (B, …) int64, for features z (B, …, F) and their
        :meth:`gate_extra` (B, …, E); all 0 while the gate is unfitted (or K = 1)."""
        if self.components == 1 or not bool(self.gate.fitted):
            return torch.zeros(z.shape[:-1], dtype=torch.int64, device=z.device)
        g = self.gate_vectors(z, extra)
        shape = g.shape[:-1]
        g = g.reshape(len(g), -1, g.shape[-1])
        g = (g - self.gate_center[:, None]) / self.gate_scale[:, None]
        if isinstance(self.gate, KMeansGate):
            labels = self.gate.predict(g)
        else:  # the most responsible component; a non-finite row has NaN responsibilities
            responsibilities = self.gate(g)
            labels = responsibilities.nan_to_num(-1.0).argmax(-1)
        return labels.reshape(shape).clamp(min=0)  # non-finite rows: 0

    def gate_due(self) -> bool:
        """Whether the next fit should (re)fit the gate: it is unfitted, or ``refit_gate_every``
        fits have passed since it was fitted and fewer than ``gate_refits`` refits were made."""
        if self.components == 1:
            return False
        if not bool(self.gate.fitted):
            return True
        if self.gate_refits is not None and int(self.gate_fits) > self.gate_refits:
            return False
        return self.refit_gate_every is not None and int(self.fits_since_gate) >= (
            self.refit_gate_every
        )

    @torch.no_grad()
    def fit_gate(self, z: torch.Tensor, extra: torch.Tensor) -> None:
        """Fit every trial's gate on rows z (B, T, F) with their :meth:`gate_extra`
        (B, T, E): the gate vectors are standardised per trial and dimension (a constant
        dimension is left as it is), then clustered by K-means (Lloyd's iterations from K
        distinct rows drawn from trial b's own stream, keyed by seed + b), all trials in
        one batched fit; the Gaussian mixture starts its EM from that partition."""
        g = self.gate_vectors(z, extra)
        B, T, _ = g.shape
        K = self.components
        if T < K:
            raise ValueError(f"the gate needs at least {K} rows per trial, got {T}")
        center = g.mean(1)
        spread = g.std(1)
        scale = torch.where(spread > 1e-12 * spread.amax(-1, keepdim=True), spread, 1.0)
        g = (g - center[:, None]) / scale[:, None]
        streams = StreamRNG(B, int(self.gate_seed) + 1_000_003 * int(self.gate_fits), g.device)
        first = streams.uniform(n=T).topk(K, dim=-1).indices  # K distinct rows per trial
        init = g.gather(1, first.unsqueeze(-1).expand(-1, -1, g.shape[-1]))
        self.gate_center.copy_(center)
        self.gate_scale.copy_(scale)
        if isinstance(self.gate, KMeansGate):
            self.gate.fit(g, init=init)
        else:
            start = _partition_moments(g, self._kmeans(g, init), K, self.gate.reg_covar)
            self.gate.fit(g, init=start)
            if not (all_finite(self.gate.weights) and all_finite(self.gate.means)):
                raise RuntimeError(
                    "the Gaussian-mixture gate's EM diverged (non-finite parameters); "
                    "raise its reg_covar or use gate='kmeans'"
                )
        self.fits_since_gate.zero_()
        self.gate_fits += 1

    @torch.no_grad()
    def fit_components(self, stats, *, ridge: float | None = None, standardize: bool = False):
        """Fit the K readouts of every trial from per-component statistics (B·K instances,
        component-minor). Without ``shrinkage`` each is a ridge fit of its own rows. With
        it, each is shrunk towards the trial's global fit (all its rows: the plain critic's
        readout) by :meth:`torch_esn.RidgeStatistics.solve_towards`, λ = shrinkage, with
        one penalty for all components of a trial — with ``standardize`` the whole trial's
        n σ² divided by K (what a component of average size would have), else the plain
        ridge's identity: a component with few rows stays near the global readout, one with
        many follows its own rows."""
        ridge = self.readout.ridge if ridge is None else ridge
        if self.shrinkage is None:
            self.readout.fit_statistics(stats, ridge=ridge, standardize=standardize)
            return
        B, K = len(self.h), self.components
        whole = type(stats)(
            *(
                getattr(stats, name).view(B, K, *getattr(stats, name).shape[1:]).sum(1)
                for name in ("gram", "cross", "target_power", "count")
            ),
            bias=stats.bias,
        )
        solve = dict(regularize_bias=self.readout.regularize_bias, standardize=standardize)
        overall = whole.solve(ridge, **solve)  # (B, F', 1)
        penalty = whole.penalty(standardize).expand(whole.gram.shape[:-1])
        if standardize:  # n σ² of the whole trial: a component of average size has n / K
            penalty = penalty / K
        penalty = penalty.clamp(min=torch.finfo(penalty.dtype).tiny).repeat_interleave(K, 0)
        coefficients = stats.solve_towards(
            overall.repeat_interleave(K, 0), self.shrinkage, penalty=penalty
        )
        self.readout.set_coefficients(coefficients)

    def fit_readout(
        self, statistics, *, ridge: float | None = None, standardize: bool = False
    ) -> None:
        """Fit the K readouts of every trial from per-component statistics
        (:meth:`fit_components`) and count the fit (for ``refit_gate_every``); with K = 1
        the plain critic's fit."""
        if self.components == 1:
            self.readout.fit_statistics(statistics, ridge=ridge, standardize=standardize)
            return
        self.fit_components(statistics, ridge=ridge, standardize=standardize)
        self.count_fit()

    def _kmeans(self, g: torch.Tensor, init: torch.Tensor) -> torch.Tensor:
        """K-means labels (B, T) of standardised gate vectors g from centres ``init``."""
        B, _, D = g.shape
        kmeans = KMeansGate(self.components, D, instances=B, dtype=g.dtype, device=g.device)
        return kmeans.fit(g, init=init).predict(g)

    def count_fit(self) -> None:
        """Count a readout fit made outside :meth:`fit_readout` (for ``refit_gate_every``)."""
        self.fits_since_gate += 1

    def row_gate(self) -> dict:
        """What the last :meth:`commit` was gated on, for the trainer's rows: its component
        (B,) and the :meth:`gate_extra` that went into its gate vector (B, E)."""
        return {"component": self.chosen_component, "gate_extra": self.chosen_gate_extra}

    # ------------------------------------------------------------------ Q
    def q_of(self, z: torch.Tensor) -> torch.Tensor:
        """Q of features z (B, C, F) → (B, C), each row read by its component's readout."""
        B, K = len(self.h), self.components
        readout = self.readout
        weight = readout.weight.view(B, K, -1)
        if readout.bias is None:
            every = torch.bmm(z, weight.mT)
        else:
            every = torch.baddbmm(readout.bias.view(B, 1, K), z, weight.mT)  # (B, C, K)
        extra = self.gate_extra()
        labels = self.components_of(z, extra[:, None].expand(*z.shape[:-1], extra.shape[-1]))
        self._labels = labels
        q = every.gather(-1, labels.unsqueeze(-1))[..., 0]
        self._q = q
        return q

    def commit(self, action: torch.Tensor) -> torch.Tensor:
        """Keep the chosen action's tentative state; remembers its component
        (``chosen_component``), what its gate saw besides z (``chosen_gate_extra``), its Q
        (the next step's previous Q) and its observation (the next step's history)."""
        if self._labels is None or self._q is None:
            raise RuntimeError("call q_values before commit")
        rows = torch.arange(len(action), device=action.device)
        self.chosen_component = self._labels[rows, action]
        self.chosen_gate_extra = self.gate_extra().clone()
        self.last_q.copy_(self._q[rows, action])
        self._labels = self._q = None
        chosen = super().commit(action)
        if self.gate_input in EMBEDDINGS:
            M = self.observation_size
            self.history.copy_(torch.cat([chosen[:, self._obs_columns], self.history[:, :-M]], -1))
        return chosen

    def reset(self, mask: torch.Tensor | None = None, obs: torch.Tensor | None = None) -> None:
        """A new episode: the echo state as :meth:`EchoStateFeatures.reset`; no previous Q; the
        earlier observations of a delay embedding are the first one, ``obs`` (B, M) (zero
        without it)."""
        super().reset(mask, obs)
        B = len(self.h)
        mask = torch.ones(B, dtype=torch.bool, device=self.h.device) if mask is None else mask
        mask = trial_mask(mask, B)
        self.last_q.masked_fill_(mask, 0.0)
        if self.gate_input in EMBEDDINGS:
            first = self.history.new_zeros(B, self.observation_size)
            if obs is not None:
                first = first_observation(
                    obs, B, self.observation_size, self.h, f"gate_input={self.gate_input!r}"
                )
            repeated = first.repeat(1, self.delay - 1)
            self.history.copy_(torch.where(mask.unsqueeze(-1), repeated, self.history))


def _partition_moments(g: torch.Tensor, labels: torch.Tensor, K: int, reg_covar: float) -> dict:
    """Weights (B, K), means (B, K, D) and diagonal variances + ``reg_covar`` (B, K, D) of
    the rows g (B, T, D) in each of K parts (``labels`` (B, T)): a diagonal Gaussian
    mixture's start from a hard partition (scikit-learn's ``init_params="kmeans"``, which
    regularises the start's variances as EM's). A part of one row, or a dimension constant
    within a part, has variance ``reg_covar``; an empty part keeps weight 0's floor, the mean
    of all rows and unit variance."""
    one_hot = torch.nn.functional.one_hot(labels, K).to(g)  # (B, T, K)
    counts = one_hot.sum(1)  # (B, K)
    n = counts.clamp(min=1).unsqueeze(-1)
    means = one_hot.mT @ g / n
    variances = one_hot.mT @ g.square() / n - means.square()
    empty = (counts == 0).unsqueeze(-1)
    means = torch.where(empty, g.mean(1, keepdim=True), means)
    variances = torch.where(empty, 1.0, variances.clamp(min=0) + reg_covar)
    weights = counts + 10 * torch.finfo(g.dtype).eps
    weights = weights / weights.sum(-1, keepdim=True)
    return dict(weights=weights, means=means, covariances=variances)
