"""MixtureCritic: an ESN critic whose readout is a mixture of K readouts, gated on the echo
state or on the echo state and the last Q value (thesis ch. 7.3, proposed there, built
here)."""

from __future__ import annotations

import torch

from torch_esn import KMeansGate, Readout

from ..streams import StreamRNG
from .esn import ESNCritic

GATE_INPUTS = ("echo", "echo+q")


class MixtureCritic(ESNCritic):
    r"""An :class:`ESNCritic` with K readouts per trial, one per region of its echo space.

    A K-means gate (one per trial, :class:`torch_esn.KMeansGate`) assigns every candidate
    next state to a component k; Q is that component's readout,

    .. math:: Q(s, a) = w_{k}^\top z + c_{k}, \qquad k = \arg\min_j \|g(z) - \mu_j\|,

    with the gate vector g the standardised echo state x (``gate_input="echo"``) or x and
    the Q of the previously chosen action (``"echo+q"``: ch. 7.3's trajectory knowledge,
    which enters the gating without being fed back into the reservoir). Each component is
    fitted by its trainer on the rows its gate assigned to it
    (:class:`~rl.trainers.FiniteHorizonTrainer`: one set of window statistics per
    component). With K = 1 it is the plain critic exactly.

    The gate is fitted on the first block of rows a trainer fits (the first ``fit_every``
    steps, mostly exploration) and kept, so that every row in the trainer's window was
    assigned by the same gate. ``refit_gate_every=n`` refits it on the current block every
    n fits instead, and the trainer then restarts its window from that block (the older
    statistics belong to the old partition). "echo+q" needs refits: at the first fit every
    Q is still 0, so that first gate cannot tell rows apart by Q.

    Readout instance b·K + k is component k of trial b. TD updates are not defined for the
    mixture (train it with the finite-horizon trainer).

    Args:
        num_trials: B. hidden_size: N. components: K. gate_input: ``"echo"`` or
            ``"echo+q"``. refit_gate_every: fits between gate refits (None: never).
        shrinkage: λ of the shrinkage towards the global readout (None: none).
        the rest: :class:`ESNCritic`'s (``seed`` also keys trial b's gate draws by seed + b).
    """

    def __init__(
        self,
        num_trials: int,
        hidden_size: int = 100,
        *,
        components: int = 2,
        gate_input: str = "echo",
        refit_gate_every: int | None = None,
        shrinkage: float | None = None,
        **kwargs,
    ) -> None:
        if isinstance(components, bool) or not isinstance(components, int) or components < 1:
            raise ValueError(f"components must be a positive integer, got {components!r}")
        if gate_input not in GATE_INPUTS:
            raise ValueError(f"gate_input must be one of {list(GATE_INPUTS)}, got {gate_input!r}")
        if refit_gate_every is not None and (
            isinstance(refit_gate_every, bool)
            or not isinstance(refit_gate_every, int)
            or refit_gate_every < 1
        ):
            raise ValueError(
                f"refit_gate_every must be a positive integer or None, got {refit_gate_every!r}"
            )
        if shrinkage is not None and not (
            isinstance(shrinkage, int | float) and not isinstance(shrinkage, bool) and shrinkage > 0
        ):
            raise ValueError(f"shrinkage must be a positive number or None, got {shrinkage!r}")
        super().__init__(num_trials, hidden_size, **kwargs)
        seed = kwargs.get("seed")
        if seed is not None and not isinstance(seed, int):
            raise ValueError(f"a MixtureCritic needs an int seed (or None), got {seed!r}")
        self.components, self.gate_input, self.shrinkage = components, gate_input, shrinkage
        self.refit_gate_every = refit_gate_every
        like = self.h
        self.readout = Readout(
            self.readout.in_features,
            1,
            instances=num_trials * components,
            dtype=like.dtype,
            device=like.device,
        )
        width = hidden_size + (gate_input == "echo+q")
        self.gate = KMeansGate(
            components, width, instances=num_trials, dtype=like.dtype, device=like.device
        )
        self.register_buffer("gate_center", like.new_zeros(num_trials, width))
        self.register_buffer("gate_scale", like.new_ones(num_trials, width))
        self.register_buffer("last_q", like.new_zeros(num_trials))
        self.register_buffer("fits_since_gate", torch.zeros((), dtype=torch.int64))
        self.register_buffer("gate_fits", torch.zeros((), dtype=torch.int64))
        # trial b's gate draws are keyed by seed + b, as its reservoir is: batched = single;
        # a buffer, so a checkpoint of a seedless critic resumes with the same draws
        gate_seed = int(torch.randint(0, 2**40, ())) if seed is None else seed
        self.register_buffer("gate_seed", torch.tensor(gate_seed, dtype=torch.int64))
        self.chosen_component = torch.zeros(num_trials, dtype=torch.int64, device=like.device)
        self.chosen_gate_q = like.new_zeros(num_trials)
        self._labels: torch.Tensor | None = None
        self._q: torch.Tensor | None = None

    # ------------------------------------------------------------------ gating
    def gate_vectors(self, z: torch.Tensor, last_q: torch.Tensor) -> torch.Tensor:
        """g(z) before standardisation, (B, …, D), for features z (B, …, F) and the previous
        Q (B, …) (used with ``"echo+q"``)."""
        x = z[..., self._state_columns]
        if self.gate_input == "echo":
            return x
        return torch.cat([x, last_q.unsqueeze(-1).to(x)], -1)

    def components_of(self, z: torch.Tensor, last_q: torch.Tensor) -> torch.Tensor:
        """The component of each row, (B, …) int64, for features z (B, …, F) and previous
        Q values (B, …); all 0 while the gate is unfitted (or K = 1)."""
        if self.components == 1 or not bool(self.gate.fitted):
            return torch.zeros(z.shape[:-1], dtype=torch.int64, device=z.device)
        g = self.gate_vectors(z, last_q)
        shape = g.shape[:-1]
        g = g.reshape(len(g), -1, g.shape[-1])
        g = (g - self.gate_center[:, None]) / self.gate_scale[:, None]
        return self.gate.predict(g).reshape(shape).clamp(min=0)  # non-finite rows: 0

    def gate_due(self) -> bool:
        """Whether the next fit should (re)fit the gate: it is unfitted, or ``refit_gate_every``
        fits have passed since it was fitted."""
        if self.components == 1:
            return False
        if not bool(self.gate.fitted):
            return True
        return self.refit_gate_every is not None and int(self.fits_since_gate) >= (
            self.refit_gate_every
        )

    @torch.no_grad()
    def fit_gate(self, z: torch.Tensor, last_q: torch.Tensor) -> None:
        """Fit every trial's gate on rows z (B, T, F) with their previous Q (B, T): the gate
        vectors are standardised per trial and dimension (a constant dimension is left as it
        is), then clustered by K-means (Lloyd's iterations from K distinct rows drawn from
        trial b's own stream, keyed by seed + b), all trials in one batched fit."""
        g = self.gate_vectors(z, last_q)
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
        self.gate.fit(g, init=init)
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

    def count_fit(self) -> None:
        """Count a readout fit (for ``refit_gate_every``)."""
        self.fits_since_gate += 1

    def row_gate(self) -> dict:
        """What the last :meth:`commit` was gated on, for the trainer's rows: its component
        and the previous Q that went into its gate vector, (B,) each."""
        return {"component": self.chosen_component, "gate_q": self.chosen_gate_q}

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
        labels = self.components_of(z, self.last_q[:, None].expand(z.shape[:-1]))
        self._labels = labels
        q = every.gather(-1, labels.unsqueeze(-1))[..., 0]
        self._q = q
        return q

    def commit(self, action: torch.Tensor) -> torch.Tensor:
        """Keep the chosen action's tentative state; remembers its component
        (``chosen_component``) and Q (the next step's previous Q)."""
        if self._labels is None or self._q is None:
            raise RuntimeError("call q_values before commit")
        rows = torch.arange(len(action), device=action.device)
        self.chosen_component = self._labels[rows, action]
        self.chosen_gate_q = self.last_q.clone()
        self.last_q.copy_(self._q[rows, action])
        self._labels = self._q = None
        return super().commit(action)

    def reset(self, mask: torch.Tensor | None = None, obs: torch.Tensor | None = None) -> None:
        """A new episode: the echo state as :meth:`ESNCritic.reset`; no previous Q."""
        super().reset(mask, obs)
        if mask is None:
            self.last_q.zero_()
        else:
            self.last_q.masked_fill_(mask, 0.0)

    def q_gradient(self, memory):
        raise TypeError("a MixtureCritic is fitted by FiniteHorizonTrainer, not by TD steps")

    def update(self, *args, **kwargs):
        raise TypeError("a MixtureCritic is fitted by FiniteHorizonTrainer, not by TD steps")

    add_to_parameters = update
