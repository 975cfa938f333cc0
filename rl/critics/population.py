"""Populations of critics that vote (thesis ch. 4.7, proposed there, built here).

Only some randomly drawn reservoirs evolve the attractor a task needs (chapter 6: the
Modified Mountain Car is learned excellently or not at all). An agent made of P critics
that vote on each action should act like its better members. B agents × P members run as
one critic of B·P instances, so the population costs one batched program.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from torch import nn

from torch_esn.coefficients import COEFFICIENTS, coefficient_changes

from .esn import ESNCritic
from .protocol import StatisticsLayout

RULES = ("majority", "mean", "fit")


class VotingCritic(nn.Module):
    """B agents, each P member critics deciding together.

    ``rule="majority"``: each member votes for its greedy action (for each of them, if its
    Q values tie); the agent takes the action with most votes, ties broken by the members'
    summed Q. ``rule="mean"``: the action of highest mean Q. ``rule="fit"``: the majority
    of the agent's ``electors`` members whose last readout fit left the smallest squared
    error per row on the agent's returns (members tied with the last of them vote too, so
    before the first fit every member does); the trainer reports each fit through
    :meth:`record_fit`. All members of an agent regress the same targets, so their errors
    rank how well each one's echo states predict the agent's returns. :meth:`q_values`
    returns the agent's scores (B, C) — the vote count plus a tie-break below one, or the
    mean Q — whose argmax is the agent's action; they are not Q values, so train with a
    trainer that only ranks them (:class:`~rl.trainers.FiniteHorizonTrainer`): it
    implements :class:`~rl.critics.LinearReadoutCritic` (its members' readouts, laid out
    by ``statistics_layout``), not :class:`~rl.critics.TDCritic`.

    Every member learns from the agent's own trajectory: its echo state follows the
    actions the agent took, and its readout is fitted on that trajectory's returns. A
    member trained on its own counterfactual actions would need its own environment; the
    shared trajectory is the one all of them must predict, and it is on-policy for the
    agent (the policy the returns belong to).

    Args:
        members: a critic over B·P instances whose ``commit`` returns (B·P, F) memories
            (an :class:`~rl.critics.ESNCritic`); instance b·P + p is member p of agent b.
        population: P. rule: ``"majority"``, ``"mean"`` or ``"fit"``.
        electors: for ``rule="fit"``, how many of the best-fitting members vote (1 … P;
            default ⌈P/2⌉).
    """

    def __init__(
        self,
        members: nn.Module,
        population: int,
        rule: str = "majority",
        electors: int | None = None,
    ) -> None:
        super().__init__()
        if isinstance(population, bool) or not isinstance(population, int) or population < 1:
            raise ValueError(f"population must be a positive integer, got {population!r}")
        if rule not in RULES:
            raise ValueError(f"rule must be one of {list(RULES)}, got {rule!r}")
        if electors is not None and rule != "fit":
            raise ValueError(f"electors is for rule='fit', got rule={rule!r}")
        electors = -(-population // 2) if electors is None else electors
        if isinstance(electors, bool) or not isinstance(electors, int):
            raise ValueError(f"electors must be an integer, got {electors!r}")
        if not 1 <= electors <= population:
            raise ValueError(f"electors must be in 1 … {population} (population), got {electors}")
        instances = members.readout.instances
        if instances % population:
            raise ValueError(
                f"the members' {instances} instances are not a multiple of population {population}"
            )
        self.members, self.population, self.rule = members, population, rule
        self.num_actions = members.num_actions
        self.num_features = members.num_features
        self.num_agents = instances // population
        self.electors = electors
        self.statistics_layout = StatisticsLayout(population=population, fit_records=rule == "fit")
        weight = members.readout.weight
        # each member's squared error per row at its last fit; zeros before any fit
        self.register_buffer(
            "fit_error",
            torch.zeros(self.num_agents, population, dtype=weight.dtype, device=weight.device),
        )

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # a state saved before the fit errors were kept has none: every member votes again
        state_dict.setdefault(prefix + "fit_error", torch.zeros_like(self.fit_error))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    @classmethod
    def of_esn_critics(
        cls,
        agents: int,
        population: int,
        *,
        seed: int | Sequence[int] = 0,
        rule: str = "majority",
        electors: int | None = None,
        member_settings: Mapping[str, Sequence[float]] | None = None,
        **esn_kwargs,
    ) -> VotingCritic:
        """B = ``agents`` agents of P = ``population`` :class:`~rl.critics.ESNCritic` members
        (``esn_kwargs``), member p of agent b seeded (seed + b)·P + p: agent b of agents
        seeded s is then the one agent seeded s + b, so a run of many agents splits into
        chunks exactly. ``seed`` may also be one seed s_b per agent (members s_b·P + p).
        Member settings given per member (``spectral_radius`` etc., B·P values) are laid out
        agent-major: member p of agent b is entry b·P + p.

        ``member_settings`` makes every agent's members differ alike: P values of
        ``spectral_radius``, ``input_scale`` or ``leak_rate``, member p of every agent taking
        entry p (each agent a population of the same mixed reservoirs); they replace
        ``esn_kwargs``' values of the same name."""
        for name, values in (member_settings or {}).items():
            if name not in COEFFICIENTS:
                raise ValueError(f"member_settings may set {', '.join(COEFFICIENTS)}, got {name!r}")
            if (
                isinstance(values, str)
                or not isinstance(values, Sequence)
                or len(values) != population
            ):
                raise ValueError(
                    f"member_settings[{name!r}] must hold one value per member ({population}), "
                    f"got {values!r}"
                )
            esn_kwargs.update(coefficient_changes({name: [float(v) for v in values] * agents}))
        one = isinstance(seed, int) and not isinstance(seed, bool)
        agent_seeds = [seed + b for b in range(agents)] if one else seed
        if (
            not isinstance(agent_seeds, Sequence)
            or len(agent_seeds) != agents
            or any(isinstance(s, bool) or not isinstance(s, int) for s in agent_seeds)
        ):
            raise ValueError(
                f"seed must be an integer or one integer per agent ({agents}), got {seed!r}"
            )
        seeds = [s * population + p for s in agent_seeds for p in range(population)]
        members = ESNCritic(agents * population, seed=seeds, **esn_kwargs)
        return cls(members, population, rule, electors)

    @property
    def readout(self):
        return self.members.readout

    def _spread(self, tensor: torch.Tensor) -> torch.Tensor:
        return tensor.repeat_interleave(self.population, 0)

    def member_q_values(self, obs: torch.Tensor) -> torch.Tensor:
        """Every member's Q, (B, P, C), for the agents' observations (B, M)."""
        q = self.members.q_values(self._spread(obs))
        return q.view(self.num_agents, self.population, -1)

    def q_values(self, obs: torch.Tensor) -> torch.Tensor:
        """The agents' action scores, (B, C) (class docstring)."""
        q = self.member_q_values(obs)
        if self.rule == "mean":
            return q.mean(1)
        voter = q.new_ones((*q.shape[:2], 1))
        if self.rule == "fit":
            voter = self.voters().unsqueeze(-1).to(q.dtype)
        # a member votes for each of its greedy actions (several when its Q values tie),
        # so an agent ties exactly where all its members do
        votes = ((q == q.amax(-1, keepdim=True)).to(q.dtype) * voter).sum(1)
        total = (q * voter).sum(1)
        low, high = total.amin(-1, keepdim=True), total.amax(-1, keepdim=True)
        tie_break = 0.5 * (total - low) / (high - low).clamp(min=torch.finfo(q.dtype).tiny)
        return votes + tie_break

    def voters(self) -> torch.Tensor:
        """(B, P) which members vote under ``rule="fit"``: those whose last fit error is at
        most the ``electors``-th smallest of their agent's."""
        kth = self.fit_error.kthvalue(self.electors, dim=1, keepdim=True).values
        return self.fit_error <= kth

    @torch.no_grad()
    def fit_readout(
        self, statistics, *, ridge: float | None = None, standardize: bool = False
    ) -> None:
        """Fit every member's readout from its statistics (B·P instances, member p of agent
        b at b·P + p) and record each member's fit error (:meth:`record_fit`)."""
        self.members.readout.fit_statistics(statistics, ridge=ridge, standardize=standardize)
        self.record_fit(statistics)

    @torch.no_grad()
    def record_fit(self, statistics) -> None:
        """Keep each member's squared error per row, (B, P), of its readout on the window
        whose :class:`~torch_esn.RidgeStatistics` (B·P instances) it was just fitted on."""
        error = statistics.residual(self.members.readout.coefficients())[..., 0]
        error = error / statistics.count.clamp(min=1)
        self.fit_error.copy_(error.view(self.num_agents, self.population))

    def commit(self, action: torch.Tensor) -> torch.Tensor:
        """Every member commits the agent's action; their memories, (B, P, F)."""
        memory = self.members.commit(self._spread(action))
        return memory.view(self.num_agents, self.population, *memory.shape[1:])

    def reset(self, mask: torch.Tensor | None = None, obs: torch.Tensor | None = None) -> None:
        self.members.reset(
            None if mask is None else self._spread(mask), None if obs is None else self._spread(obs)
        )
