"""SARSA and SARSA(λ): one TD update per step for any critic (thesis Algorithms 1 and 2,
ESN_td), with eligibility traces as an option."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from torch_esn import checks

from ..critics.protocol import SparseTDCritic, TDCritic, require
from .exploration import Exploration
from .loop import TrainingLoop
from .precondition import KINDS, Preconditioner

TRACES = ("accumulating", "replacing")


class SarsaTrainer(TrainingLoop):
    r"""SARSA (Algorithms 1 and 2): Q(s, a) ← Q + α (r + γ Q(s', a') − Q), the target r
    alone when s' is a goal (an episode cut off at ``max_steps`` is not learned from).
    Each step makes one update: the previous transition's, once a' has been chosen.

    For the lookup table ``rate`` is α (α = 0.5, γ = 1 reproduce the thesis's table best).
    For an :class:`~rl.critics.FNNCritic` the per-layer rates live in the critic and
    ``rate`` scales them (1.0). For an :class:`~rl.critics.ESNCritic` this is ESN_td: the
    readout follows the TD-error gradient with ``rate`` (thesis: 0.0005, γ = 0.9).
    ``skip_random=True`` leaves random-action steps out of training, as the thesis does
    for its networks.

    **SARSA(λ).** With ``trace_decay=λ > 0`` every update moves all recently visited
    (s, a) along an eligibility trace (the backward view, Sutton & Barto ch. 12):

    .. math:: e \leftarrow \gamma\lambda\, e + \nabla_\theta Q(s, a), \qquad
              \theta \leftarrow \theta + \alpha\, \delta\, e, \qquad
              \delta = r + \gamma Q(s', a') - Q(s, a)

    per trial, with ``traces="accumulating"`` (above) or ``"replacing"`` (e ← ∇Q where the
    gradient is nonzero, γλ e elsewhere: for the table's one-hot gradients, the replacing
    traces of Singh & Sutton 1996). Traces are cut (zeroed) at every episode end, at a
    transition not learned from (a time-out, or a skipped random step), and with
    ``cut_traces_at_random=True`` whenever the next action is random (Watkins-style).
    λ = 0 is plain SARSA.

    **Normalised steps.** ``normalize=True`` divides each step by 1 + ‖∇Q(s, a)‖² (the
    normalised LMS rule; 1 + ∇Qᵀ P ∇Q when preconditioned): the step's effect on Q(s, a)
    then no longer grows with the scale or number of the features.

    **Preconditioned steps.** ``precondition="full"`` (or ``"diagonal"``) steps along
    P e instead of e, P the inverse covariance of the critic's recent gradients
    (:class:`~rl.trainers.precondition.Preconditioner`, ``precondition_window``,
    ``precondition_every``, ``precondition_ridge``). An echo-state critic's features are
    so nearly collinear that plain TD steps cannot move along most directions in any
    feasible number of steps; preconditioned, ESN_td learns.
    """

    def __init__(
        self,
        env,
        critic,
        exploration: Exploration,
        *,
        rate: float = 0.5,
        gamma: float = 1.0,
        skip_random: bool = False,
        trace_decay: float = 0.0,
        traces: str = "accumulating",
        cut_traces_at_random: bool = False,
        normalize: bool = False,
        precondition: str | None = None,
        precondition_window: int = 20_000,
        precondition_every: int = 1000,
        precondition_ridge: float = 1e-3,
        seed: int | Sequence[int] = 0,
        writer=None,
        step_threads: int | None = 1,
    ) -> None:
        require(critic, TDCritic, "SarsaTrainer")
        rate = checks.finite_number("rate", rate, minimum=0.0)
        gamma = checks.finite_number("gamma", gamma, minimum=0.0, maximum=1.0)
        super().__init__(env, critic, exploration, seed, writer, step_threads=step_threads)
        if not 0.0 <= float(trace_decay) <= 1.0:
            raise ValueError(f"trace_decay must lie in [0, 1], got {trace_decay!r}")
        # tables and tile coders step their traces along their few nonzero gradient entries
        self.sparse_gradient = isinstance(critic, SparseTDCritic)
        if traces not in TRACES:
            raise ValueError(f"traces must be one of {list(TRACES)}, got {traces!r}")
        self.rate, self.gamma, self.skip_random = rate, gamma, skip_random
        self.trace_decay, self.traces = float(trace_decay), traces
        self.cut_traces_at_random = bool(cut_traces_at_random)
        self.normalize = bool(normalize)
        self.precondition = precondition
        self._precondition_settings = dict(
            kind=precondition,
            window=precondition_window,
            every=precondition_every,
            ridge=precondition_ridge,
            device=env.device,
        )
        self.preconditioner: Preconditioner | None = None  # built at the first update
        if precondition is not None and precondition not in KINDS:
            raise ValueError(
                f"precondition must be None or one of {list(KINDS)}, got {precondition!r}"
            )
        self.pending = None  # the last transition, waiting for a'
        self.trace: torch.Tensor | None = None  # (B, P) eligibility, built on first use

    def restart(self) -> torch.Tensor:
        self.pending = None
        if self.trace is not None:
            self.trace.zero_()
        return super().restart()

    def _trainer_state(self) -> dict:
        return {
            "pending": None if self.pending is None else list(self.pending),
            "trace": None if self.trace is None else self.trace.clone(),
            "preconditioner": None
            if self.preconditioner is None
            else self.preconditioner.state_dict(),
        }

    def _load_trainer_state(self, state: dict) -> None:
        pending = state["pending"]
        self.pending = None if pending is None else tuple(pending)
        trace = state.get("trace")
        self.trace = None if trace is None else trace.clone()
        if state.get("preconditioner") is not None:
            self.preconditioner = Preconditioner(
                len(self.trace), self.trace.shape[-1], **self._precondition_settings
            )
            self.preconditioner.load_state_dict(state["preconditioner"])

    def step(self, step: int, obs: torch.Tensor) -> torch.Tensor:
        critic = self.critic
        q = critic.q_values(obs)
        action, random = self.choose(q, step)
        memory = critic.commit(action)
        if self.pending is not None:  # the previous transition, now that a' is known
            prev_memory, reward, bootstrap, learn, ended = self.pending
            q_next = q.gather(1, action[:, None])[:, 0]
            target = torch.where(bootstrap, reward + self.gamma * q_next, reward)
            if self.trace_decay > 0 or self.normalize or self.precondition:
                error = self._trace_update(prev_memory, target, learn, ended, random)
            else:
                error = critic.update(prev_memory, target, self.rate, learn)
            if self.writer is not None and (step + 1) % self.log_every == 0 and bool(learn.any()):
                self.writer.add_scalar("train/td_error", float(error[learn].abs().mean()), step)
        next_obs, reward, terminated, done = self.env_step(step, action)
        # A goal ends the episode (target r alone); a time-out is not learned from.
        learn = terminated | ~done
        if self.skip_random:
            learn = learn & ~random
        self.pending = (memory, reward, ~terminated, learn, done)
        return next_obs

    @torch.no_grad()
    def _trace_update(self, memory, target, learn, ended, next_random) -> torch.Tensor:
        """One SARSA(λ) step on every trial; returns the TD errors."""
        if self.sparse_gradient and not self.normalize and self.precondition is None:
            sparse = self.critic.q_gradient_sparse(memory)
            return self._sparse_trace_update(sparse, target, learn, ended, next_random)
        q, gradient = self.critic.q_gradient(memory)
        if self.trace is None:
            self.trace = torch.zeros_like(gradient)
        if self.precondition and self.preconditioner is None:
            self.preconditioner = Preconditioner(
                len(gradient), gradient.shape[-1], **self._precondition_settings
            )
        decayed = self.trace.mul_(self.gamma * self.trace_decay)
        if self.traces == "replacing":
            trace = torch.where(gradient != 0, gradient, decayed)
        else:
            trace = decayed.add_(gradient)
        trace = torch.where(learn.unsqueeze(-1), trace, 0.0)  # not learned from: cut
        error = target - q
        direction, metric = trace, gradient
        if self.preconditioner is not None:
            self.preconditioner.observe(gradient, learn)
            if self.normalize and self.trace_decay > 0:  # P e and P g in one product
                both = self.preconditioner.apply(torch.stack([trace, gradient], -1))
                direction, metric = both.unbind(-1)
            else:  # with λ = 0 the trace is the gradient
                direction = metric = self.preconditioner.apply(trace)
        rate = self.rate
        if self.normalize:  # by the step's own effect on Q(s, a): 1 + gᵀ(P)g
            rate = rate / (1.0 + (gradient * metric).sum(-1))
        step = torch.where(learn, rate * error, 0.0).unsqueeze(-1)
        self.critic.add_to_parameters(step * self.critic.parameter_rates * direction)
        cut = ended | (next_random if self.cut_traces_at_random else torch.zeros_like(ended))
        self.trace = torch.where(cut.unsqueeze(-1), 0.0, trace)
        return error

    def _sparse_trace_update(self, sparse, target, learn, ended, next_random) -> torch.Tensor:
        """:meth:`_trace_update` for critics whose gradient has a few nonzero entries
        (tables, tile coders: ``q_gradient_sparse`` gives their indices and values): the
        same arithmetic in three passes over the trace instead of ten."""
        q, index, value = sparse
        if self.trace is None:
            self.trace = torch.zeros_like(self.critic.parameters_view())
        trace = self.trace.mul_(self.gamma * self.trace_decay)
        if self.traces == "replacing":
            trace.scatter_(1, index, value)
        else:
            trace.scatter_add_(1, index, value)
        if not bool(learn.all()):  # not learned from: cut (whole-trace passes are costly)
            trace[~learn] = 0.0
        error = target - q
        step = torch.where(learn, self.rate * self.critic.parameter_rates * error, 0.0)
        self.critic.parameters_view().addcmul_(trace, step.unsqueeze(-1))
        cut = ended | (next_random if self.cut_traces_at_random else torch.zeros_like(ended))
        if bool(cut.any()):
            trace[cut] = 0.0
        return error
