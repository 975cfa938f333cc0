"""What a trainer or an analysis needs of a critic, as runtime-checkable protocols.

A trainer checks the protocol it needs once, when it is built (:func:`require`), and then
calls only what the protocol names: it never asks a critic what it happens to have.

- :class:`Critic` — acting: ``num_actions``, ``q_values(obs)`` → (B, C), ``commit(action)``
  → the memory of the choice, ``reset(mask, obs)``, ``state_dict``/``load_state_dict``.
  Every critic implements it.
- :class:`TDCritic` — TD steps (:class:`~rl.trainers.SarsaTrainer`): ``update``,
  ``q_gradient``, ``add_to_parameters``, ``parameter_rates``.
  :class:`SparseTDCritic` adds the sparse form of the gradient (tables, tile coders).
- :class:`LinearReadoutCritic` — fitted from sufficient statistics
  (:class:`~rl.trainers.FiniteHorizonTrainer`, :class:`~rl.trainers.LSTDTrainer`):
  Q(s, a) = readout(z) for the features z (``num_features``) that ``commit`` returns; the
  readout's instances laid out by ``statistics_layout``; ``fit_readout(statistics)``.
  :class:`GatedCritic` adds a gate that assigns every row to one of K components.
- :class:`FullStateCritic` (``q_at``) and :class:`EchoStateCritic` (``echo_state``) are
  what the analyses of :mod:`rl.analysis` need.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import torch


@dataclass(frozen=True)
class StatisticsLayout:
    """How a critic's readout instances are laid out over its B trials.

    Trial b has ``population`` members (P, a voting population) and each member
    ``components`` readouts (K, a mixture); readout instance (b·P + p)·K + k is component
    k of member p of trial b. ``fit_records``: the critic keeps a record of each fit
    (the fit errors a fit-weighted vote elects by), so a readout restored by its trainer
    would not agree with it.
    """

    population: int = 1
    components: int = 1
    fit_records: bool = False


@runtime_checkable
class Critic(Protocol):
    """Acting: Q of the candidate actions, the choice committed, episodes reset."""

    num_actions: int

    def q_values(self, obs: torch.Tensor) -> torch.Tensor:
        """Q (or scores whose argmax is the action) of the C candidates, (B, C)."""

    def commit(self, action: torch.Tensor) -> torch.Tensor:
        """Keep the chosen actions (B,); returns what a later update needs of them."""

    def reset(self, mask: torch.Tensor | None = None, obs: torch.Tensor | None = None) -> None:
        """A new episode for the masked trials, whose first observations are ``obs``."""

    def state_dict(self, *args, **kwargs) -> dict: ...

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False): ...


@runtime_checkable
class TDCritic(Critic, Protocol):
    """Moved by TD steps: Q(s, a) ← Q + rate (target − Q), and the gradient of Q with
    respect to its parameters for eligibility traces."""

    parameter_rates: float | torch.Tensor

    def update(self, memory, target: torch.Tensor, rate: float, mask=None) -> torch.Tensor:
        """One TD step on the masked trials; returns the TD errors (B,)."""

    def q_gradient(self, memory) -> tuple[torch.Tensor, torch.Tensor]:
        """Q (B,) of the committed ``memory`` and its gradient (B, P)."""

    def add_to_parameters(self, step: torch.Tensor) -> None:
        """θ ← θ + step for a (B, P) step in the order of :meth:`q_gradient`."""


@runtime_checkable
class SparseTDCritic(TDCritic, Protocol):
    """A TD critic whose gradient has a few nonzero entries (tables, tile coders)."""

    def q_gradient_sparse(self, memory) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:meth:`q_gradient` as Q (B,), the nonzero entries' indices and values (B, n)."""

    def parameters_view(self) -> torch.Tensor:
        """The parameters as (B, P), a view the trainers may step in place."""


@runtime_checkable
class LinearReadoutCritic(Critic, Protocol):
    """Q(s, a) = wᵀz + c of the features z (B, ``num_features``) or, for a population,
    (B, P, ``num_features``) that :meth:`commit` returns; fitted from the sufficient
    statistics of rows z and targets by its trainer."""

    num_features: int

    @property
    def readout(self):
        """The :class:`torch_esn.Readout` of every instance (``statistics_layout``)."""

    @property
    def statistics_layout(self) -> StatisticsLayout:
        """How the readout's instances map to trials, members and components."""

    def fit_readout(
        self, statistics, *, ridge: float | None = None, standardize: bool = False
    ) -> None:
        """Fit every readout instance from :class:`torch_esn.RidgeStatistics` laid out as
        ``statistics_layout`` says."""


@runtime_checkable
class GatedCritic(LinearReadoutCritic, Protocol):
    """A linear-readout critic with K readouts per trial and a gate that assigns every
    row to one of them; each component is fitted on its own rows."""

    gate_extra_size: int
    shrinkage: float | None

    def row_gate(self) -> dict:
        """What the last commit was gated on: ``component`` (B,), ``gate_extra`` (B, E)."""

    def gate_due(self) -> bool:
        """Whether the next fit should (re)fit the gate first."""

    def fit_gate(self, z: torch.Tensor, extra: torch.Tensor) -> None:
        """Fit the gate on rows z (B, T, F) and their gate extras (B, T, E)."""

    def components_of(self, z: torch.Tensor, extra: torch.Tensor) -> torch.Tensor:
        """The component of every row, (B, …) int64."""

    def count_fit(self) -> None:
        """Count a readout fit made by the trainer outside :meth:`fit_readout`."""


@runtime_checkable
class FullStateCritic(Critic, Protocol):
    """A critic with Q at any full state, for the fixed-point analyses of ch. 4."""

    def q_at(self, states: torch.Tensor) -> torch.Tensor:
        """Q at G states per trial, (B, G, S) → (B, G, C), leaving its pending choice."""


@runtime_checkable
class EchoStateCritic(Critic, Protocol):
    """A recurrent critic whose echo state (B, N) the analyses of ch. 5 may read, save and
    restore."""

    @property
    def echo_state(self) -> torch.Tensor:
        """The echo state (B, N), the buffer itself."""

    def pending_choice(self):
        """What :meth:`q_values` left for :meth:`commit` (to save around a probe)."""

    def restore_pending_choice(self, pending) -> None:
        """Put back what :meth:`pending_choice` returned."""


def require(obj, protocol: type, needed_by: str):
    """``obj`` if it implements ``protocol``; a TypeError naming what it lacks otherwise."""
    if isinstance(obj, protocol):
        return obj
    missing = [name for name in _members(protocol) if not hasattr(obj, name)]
    lacks = f"; it lacks {', '.join(missing)}" if missing else ""
    raise TypeError(
        f"{needed_by} needs a critic implementing rl.critics.{protocol.__name__}, got "
        f"{type(obj).__name__}{lacks}"
    )


def _members(protocol: type) -> list[str]:
    names: list[str] = []
    for klass in reversed(protocol.__mro__):
        if klass in (object, Protocol, protocol.__mro__[-1]) or not getattr(
            klass, "_is_protocol", False
        ):
            continue
        for name in (*getattr(klass, "__annotations__", {}), *vars(klass)):
            if not name.startswith("_") and name not in names:
                names.append(name)
    return names
