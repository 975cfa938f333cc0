"""The echo state of an ESN critic: a reservoir per trial, and the tentative next echo
state and features of every candidate action (thesis ch. 5, Algorithm 3)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from torch_esn import EmbellishedState, Reservoir

from ..envs.base import ACTION_VALUES
from ._common import (
    action_encoding,
    check_episode_start,
    check_observation,
    first_observation,
    trial_mask,
)
from .rest import RestStateCache, RestStateTable, check_rest_grid

# The thesis's chapter-5 reservoir (ch. 5.1.3): what an ESN critic's reservoir settings
# default to (they are torch_esn.Reservoir's, documented there)
THESIS_RESERVOIR = dict(
    density=0.04, spectral_radius=0.9, distribution="binary", input_scale=0.14, input_density=0.5
)
RESERVOIR_SETTINGS = (
    "spectral_radius",
    "density",
    "distribution",
    "input_scale",
    "input_density",
    "leak_rate",
    "time_constant",
    "dt",
    "decay",
)


class EchoStateFeatures(nn.Module):
    """A reservoir per trial, driven by the observation and the chosen action, and the
    features of the echo state every candidate action would produce; what the ESN critics
    (:class:`~rl.critics.ESNCritic`, :class:`~rl.critics.MixtureCritic`) read Q from.

    Input u(t) = (s, a, b): the observation s (M values), the candidate action's encoding a
    (its value, or one-hot: ``actions``) and the bias b = 0.2; features z = [u, x, u², x²],
    ``num_features`` = 2(M + A + 1 + N) of them (206 for Mountain Car's position, a force
    and N = 100). :meth:`candidate_features` gives every candidate's tentative next state
    and features (B, C, F); :meth:`commit` keeps the chosen one (Algorithm 3). Trial b uses
    reservoir instance b (seed ``seed + b``). Defaults are the thesis's ch. 5.1.3: N = 100,
    density 0.04 with ±1 weights, spectral radius α = 0.9, W_in density 0.5 on
    U[−0.14, 0.14]; the update is plain tanh (``leak_rate`` 1) unless ``leak_rate`` or the
    thesis's leaky-integrator constants (``time_constant=0.44, decay=0.9, dt=0.1`` in
    ch. 5.1.3) are given.

    ``episode_start`` is where the echo state starts an episode: ``"zero"`` (the thesis,
    ch. 5.1.5) or ``"rest"``, the reservoir's rest state under the first observation with the
    zero action input held (:meth:`torch_esn.Reservoir.rest_state`, ``rest_iterations``
    refinement steps, then more until a step moves it by at most ``rest_tolerance`` if one
    is given): from the zero state the first steps see the input jump from 0 to s₀,
    which a reservoir reads as motion. ``rest_grid=(low, high, points)`` (one-dimensional
    observations) tabulates every trial's rest state once and interpolates at each reset
    (:class:`~rl.critics.rest.RestStateTable`); observations outside [low, high] are solved
    exactly.

    Args:
        num_trials: B, independent critics. hidden_size: N.
        observation_size: M. actions: action values (default (−1, 0, +1)) or a number of
            one-hot actions (:func:`~rl.critics.action_encoding`).
        bias: b, the constant input (the reservoir's ``input_bias``).
        squares: features [u, x, u², x²] (else [u, x]).
        episode_start, rest_iterations, rest_tolerance, rest_grid: where episodes start
            (above).
        seed: trial b's reservoir is drawn from ``seed + b`` (or ``seed[b]``).
        reservoir: the reservoir's settings (``spectral_radius``, ``density``,
            ``distribution``, ``input_scale``, ``input_density``, ``leak_rate``,
            ``time_constant``, ``dt``, ``decay``), passed to and documented by
            :class:`torch_esn.Reservoir`; unset ones are the thesis's
            (:data:`THESIS_RESERVOIR`). ``spectral_radius``, ``input_scale`` and
            ``leak_rate`` may be one value per trial, so one batch can run several
            settings on the same reservoir draws (``experiments.reservoir_screen``).
    """

    def __init__(
        self,
        num_trials: int,
        hidden_size: int = 100,
        *,
        observation_size: int = 1,
        actions: Sequence[float] | int = ACTION_VALUES,
        bias: float = 0.2,
        squares: bool = True,
        episode_start: str = "zero",
        rest_iterations: int = 30,
        rest_tolerance: float | None = None,
        rest_grid: tuple[float, float, int] | None = None,
        seed: int | Sequence[int] | None = None,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str | None = None,
        **reservoir,
    ) -> None:
        super().__init__()
        self.episode_start = check_episode_start(episode_start)
        if (
            isinstance(rest_iterations, bool)
            or not isinstance(rest_iterations, int)
            or rest_iterations < 0
        ):
            raise ValueError(f"rest_iterations must be a non-negative int, got {rest_iterations!r}")
        self.rest_iterations = rest_iterations
        self.rest_tolerance = rest_tolerance
        self.rest_grid = None if rest_grid is None else check_rest_grid(rest_grid, observation_size)
        encoding = action_encoding(actions).to(dtype=dtype, device=device)  # (C, A)
        self.num_actions, action_size = encoding.shape
        self.observation_size = observation_size
        unknown = sorted(set(reservoir) - set(RESERVOIR_SETTINGS))
        if unknown:
            raise TypeError(
                f"{type(self).__name__} got an unexpected argument {unknown[0]!r}; its "
                f"reservoir takes {', '.join(RESERVOIR_SETTINGS)}"
            )
        self.reservoir = Reservoir(
            observation_size + action_size,
            hidden_size,
            **{**THESIS_RESERVOIR, **reservoir},
            input_bias=bias,
            instances=num_trials,
            seed=seed,
            dtype=dtype,
            device=device,
        )
        self.features = EmbellishedState(squares=squares)
        inputs = observation_size + action_size + 1  # (observation, action, bias)
        self.num_features = self.features.num_features(inputs, hidden_size)
        self.bias = bias
        self.register_buffer("h", torch.zeros(num_trials, hidden_size, dtype=dtype, device=device))
        self.register_buffer("actions", encoding)
        # the (a, b) columns of the candidate inputs u = (s, a, b)
        action_bias = torch.cat([encoding, torch.full_like(encoding[:, :1], bias)], -1)
        self.register_buffer("action_bias", action_bias.unsqueeze(0), persistent=False)
        self._features: torch.Tensor | None = None
        self._columns = self.features.columns(inputs, hidden_size)
        self.state_columns = self._columns["x"]
        self._rest_action = torch.zeros(action_size, dtype=dtype, device=device)
        self._rest_table = None
        if self.rest_grid is not None:
            self._rest_table = RestStateTable(
                self.rest_grid, self._rest_action, rest_iterations, rest_tolerance
            )
        self._rest_cache = RestStateCache()

    def candidate_features(self, obs: torch.Tensor) -> torch.Tensor:
        """Tentative next states for the C actions and their features (B, C, F), kept for
        :meth:`commit`."""
        self._features = self.features_of(obs, self.h)
        return self._features

    def features_of(self, obs: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """The features (R, C, F) of the C candidate next states from echo states ``h``
        (R, N) under observations ``obs`` (R, M); row r uses reservoir instance r // (R/B)
        (any R when there is one trial). No checks, no state kept."""
        R, C = h.shape[0], self.num_actions
        state = obs.unsqueeze(1).expand(R, C, obs.shape[-1])
        u = torch.cat([state, self.action_bias.expand(R, C, -1)], -1)  # (R, C, M + A + 1)
        # z = [u, x, u², x²] written in place: the fused kernel puts x and x² straight into
        # their columns (no concatenation of R·C·F values at every step)
        columns = self._columns
        z = u.new_empty(R, C, self.num_features)
        z[..., columns["u"]] = u
        if "u2" in columns:
            torch.mul(u, u, out=z[..., columns["u2"]])
        squares = z[..., columns["x2"]] if "x2" in columns else None
        self.reservoir.candidate_steps(u[..., :-1], h, out=z[..., columns["x"]], squares=squares)
        return z

    def start_states(self, obs: torch.Tensor) -> torch.Tensor:
        """Echo states (R, N) that episodes with first observations ``obs`` (R, M) start
        from (``episode_start``: zero, or the exact rest state; no table, no cache); row r
        uses instance r // (R/B)."""
        if self.episode_start == "zero":
            return self.h.new_zeros(obs.shape[0], self.h.shape[1])
        u = torch.cat([obs, self._rest_action.expand(len(obs), -1)], -1)  # (s, a = 0)
        return self.reservoir.rest_state(
            u, iterations=self.rest_iterations, tolerance=self.rest_tolerance
        )

    @torch.no_grad()
    def q_values(self, obs: torch.Tensor) -> torch.Tensor:
        """Q of each candidate action, (B, C), for observations (B, M): the subclass's
        ``q_of`` (its readout) of :meth:`candidate_features`."""
        obs = check_observation(obs, len(self.h), self.observation_size, self.h)
        return self.q_of(self.candidate_features(obs))

    @property
    def echo_state(self) -> torch.Tensor:
        """The echo state (B, N), the buffer itself."""
        return self.h

    def pending_choice(self):
        """The candidates :meth:`candidate_features` left for :meth:`commit` (or None)."""
        return self._features

    def restore_pending_choice(self, pending) -> None:
        """Put back what :meth:`pending_choice` returned (after a probe of the critic)."""
        self._features = pending

    def commit(self, action: torch.Tensor) -> torch.Tensor:
        """Keep the tentative state of the chosen actions (B,); returns their features z
        (B, F), the memory of the choice: Q(s, a) is read from z."""
        if self._features is None:
            raise RuntimeError("call q_values before commit")
        rows = torch.arange(len(action), device=action.device)
        chosen = self._features[rows, action]
        self.h.copy_(chosen[:, self.state_columns])
        self._features = None
        return chosen

    def reset(self, mask: torch.Tensor | None = None, obs: torch.Tensor | None = None) -> None:
        """A new episode for the masked trials (all when ``mask`` is None): their echo
        state is zeroed (ch. 5.1.5) or, with ``episode_start="rest"``, set to the rest
        state under their first observation ``obs`` (B, M) and the zero action input."""
        B = len(self.h)
        mask = None if mask is None else trial_mask(mask, B)
        if self.episode_start == "zero":
            if mask is None:
                self.h.zero_()
            else:
                self.h.masked_fill_(mask.unsqueeze(-1), 0.0)
            return
        obs = first_observation(obs, B, self.observation_size, self.h)
        mask = torch.ones(B, dtype=torch.bool, device=self.h.device) if mask is None else mask
        if self._rest_table is not None:
            self._rest_table.iterations = self.rest_iterations
            self._rest_table.tolerance = self.rest_tolerance
            rest, outside = self._rest_table(self.reservoir, obs)
            self.h.copy_(torch.where(mask.unsqueeze(-1), rest, self.h))
            mask = mask & outside  # left for the exact solve
            if not bool(mask.any()):
                return
        solve = (self.rest_iterations, self.rest_tolerance)
        cached, hit = self._rest_cache.lookup(self.reservoir, obs, solve)
        self.h.copy_(torch.where((mask & hit).unsqueeze(-1), cached, self.h))
        mask = mask & ~hit
        if not bool(mask.any()):
            return
        trials = mask.nonzero()[:, 0]
        first = obs[trials]
        u = torch.cat([first, self._rest_action.expand(len(first), -1)], -1)  # (s, a = 0)
        rest = self.reservoir.rest_state(
            u, instances=trials, iterations=self.rest_iterations, tolerance=self.rest_tolerance
        )
        self.h[trials] = rest
        self._rest_cache.store(trials, first, rest)
