"""Greedy readout selection: keep a refit's readout only if the policy it makes is no worse.

From one fixed start, with deterministic dynamics and the echo state restarted every
episode, a greedy policy repeats one episode until a refit changes the readout, so one
whole greedy episode — one without a random action — measures a policy exactly. A refit
is then a proposal: its readout drives the next whole greedy episode, and it is kept if
that episode reaches the goal in no more steps than the readout it replaced took;
otherwise the replaced readout is restored — as soon as the new one has taken more steps
than the old one needed, since it cannot be shorter after that. While ε > 0, an episode
with a random action judges nothing (the proposal waits for a whole one). Every step of a
rejected proposal is a step of the run (nothing is simulated aside), and the statistics
keep every row, so later refits still learn from it.
"""

from __future__ import annotations

import torch

_IDLE, _WAITING, _JUDGED = 0, 1, 2  # the readout in use is kept / a proposal / on trial


class ReadoutSelection:
    """Per trial: the kept readout's coefficients and its episode length, and whether the
    readout in use is a proposal waiting for a whole episode or on trial in one.

    A trial's state moves on four events. At a refit (:meth:`before_fit` with the
    coefficients in use, :meth:`after_fit`): the readout in use is kept aside if it was the
    kept one (a proposal not yet judged is dropped for the new one), and the new readout
    waits for a whole episode — or is on trial at once if its trial is between episodes.
    At an episode's end (:meth:`episode_ends`): a waiting proposal goes on trial for the
    next episode; one on trial is kept if it reached the goal in no more steps than the
    kept readout's episode (L ≤ L_kept; any goal if no length is known yet), and otherwise
    the kept readout is restored; where no length is known, a whole episode of the readout
    in use measures it. At a random action (:meth:`explored`): the episode is no longer
    whole, and a proposal on trial in it waits for its next whole episode. After every step
    (:meth:`overran`): a proposal on trial whose episode has taken L_kept steps without the
    goal is rejected there. An episode is whole if it ran under one readout from its start
    without a random action.

    With ``backoff``, a trial whose last k proposals were all rejected lets the next
    2^k − 1 refits pass unproposed (each is undone at once, :meth:`after_fit`): a proposal
    that does not improve costs the steps it runs past the kept length, and once refits stop
    improving on a policy, trying each of them costs more than they find. A proposal kept
    with a shorter episode, or a move of the goal, restarts the count.

    Args:
        trials: B.
        instances: the readout's instances per trial (a population's members, ch. 4.7),
            kept and restored together.
        backoff: skip refits after rejected proposals, as above.
    """

    def __init__(self, trials: int, instances: int = 1, device=None, backoff: bool = False) -> None:
        self.instances, self.backoff = instances, backoff
        # per trial: proposals rejected in a row, and refits still to let pass (backoff)
        self.streak = torch.zeros(trials, dtype=torch.int64, device=device)
        self.wait = torch.zeros(trials, dtype=torch.int64, device=device)
        self.phase = torch.zeros(trials, dtype=torch.int64, device=device)
        # the kept readout's greedy goal-episode length (0: none measured yet)
        self.kept_length = torch.zeros(trials, dtype=torch.int64, device=device)
        self.kept: torch.Tensor | None = None  # (B·instances, F', out) once a refit came
        # whether the episode under way has run greedily under the readout in use throughout
        self.whole = torch.zeros(trials, dtype=torch.bool, device=device)
        self.accepted = torch.zeros(trials, dtype=torch.int64, device=device)
        self.rejected = torch.zeros(trials, dtype=torch.int64, device=device)

    def forget(self) -> None:
        """Drop every kept length and pending proposal, and count no episode under way as
        whole (the goal moved, or the episodes were cut short): the readout in use stays,
        to be measured anew."""
        self.phase.zero_()
        self.kept_length.zero_()
        self.whole.zero_()
        self.streak.zero_()
        self.wait.zero_()

    def before_fit(self, coefficients: torch.Tensor) -> None:
        """Before a refit: keep aside the readout in use where it is the kept one (a known
        length and nothing pending), ``coefficients`` (B·instances, F', out)."""
        keep = (self.phase == _IDLE) & (self.kept_length > 0)
        if self.kept is None:
            self.kept = coefficients.detach().clone()
        else:
            self.kept = torch.where(self._per_instance(keep), coefficients.detach(), self.kept)

    def after_fit(self, episode_steps: torch.Tensor) -> torch.Tensor:
        """After a refit: its readout is a proposal, on trial at once where the trial is
        between episodes (``episode_steps`` 0) — except where the backoff lets it pass;
        returns those trials (B,), whose kept readout must be restored (:meth:`restore`)."""
        passing = (self.wait > 0) & (self.phase == _IDLE) & (self.kept_length > 0)
        self.wait = self.wait - passing.long()
        between = episode_steps == 0
        self.whole = torch.where(passing, self.whole, between)
        self.phase = torch.where(passing, _IDLE, torch.where(between, _JUDGED, _WAITING))
        return passing

    def explored(self, random: torch.Tensor) -> None:
        """The trials (B,) whose episode under way took a random action this step: it is
        not whole, and a proposal on trial in it waits for its next whole episode."""
        if not bool(random.any()):  # most steps: nothing to record
            return
        self.phase = torch.where(random & (self.phase == _JUDGED), _WAITING, self.phase)
        self.whole = self.whole & ~random

    def episode_ends(
        self, done: torch.Tensor, goal: torch.Tensor, lengths: torch.Tensor
    ) -> torch.Tensor:
        """Judge the proposals whose whole episode ended; returns the trials (B,) whose kept
        readout must be restored (:meth:`restore`)."""
        judged = done & (self.phase == _JUDGED)
        unknown = self.kept_length == 0
        accept = judged & goal & (unknown | (lengths <= self.kept_length))
        reject = judged & ~accept & ~unknown
        measured = done & goal & unknown & (self.phase == _IDLE) & self.whole
        shorter = accept & ~unknown & (lengths < self.kept_length)
        self.kept_length = torch.where(accept | measured, lengths, self.kept_length)
        self.accepted += accept
        self.rejected += reject
        self._count(reject, shorter)
        waiting = done & (self.phase == _WAITING)
        self.phase = torch.where(judged, _IDLE, torch.where(waiting, _JUDGED, self.phase))
        self.whole = self.whole | done  # the next episode starts under the readout then in use
        return reject

    def overran(self, episode_steps: torch.Tensor) -> torch.Tensor:
        """The trials (B,) whose proposal on trial has taken its kept readout's steps
        without the goal: rejected now, to be restored (:meth:`restore`)."""
        reject = (
            (self.phase == _JUDGED) & (self.kept_length > 0) & (episode_steps >= self.kept_length)
        )
        if not bool(reject.any()):  # most steps: nothing to record
            return reject
        self.rejected += reject
        self._count(reject, torch.zeros_like(reject))
        self.phase = torch.where(reject, _IDLE, self.phase)
        self.whole = self.whole & ~reject
        return reject

    def _count(self, rejected: torch.Tensor, improved: torch.Tensor) -> None:
        if not self.backoff:
            return
        self.streak = torch.where(improved, 0, self.streak + rejected.long())
        self.wait = torch.where(
            rejected, (1 << self.streak.clamp(max=30)) - 1, torch.where(improved, 0, self.wait)
        )

    def restore(self, coefficients: torch.Tensor, trials: torch.Tensor) -> torch.Tensor:
        """``coefficients`` with the kept readout put back for ``trials`` (B,) bool."""
        return torch.where(self._per_instance(trials), self.kept.to(coefficients), coefficients)

    def _per_instance(self, per_trial: torch.Tensor) -> torch.Tensor:
        return per_trial.repeat_interleave(self.instances)[:, None, None]

    def state_dict(self) -> dict:
        return {
            "phase": self.phase.clone(),
            "kept_length": self.kept_length.clone(),
            "whole": self.whole.clone(),
            "streak": self.streak.clone(),
            "wait": self.wait.clone(),
            "kept": None if self.kept is None else self.kept.clone(),
            "accepted": self.accepted.clone(),
            "rejected": self.rejected.clone(),
        }

    def load_state_dict(self, state: dict) -> None:
        for name in ("phase", "kept_length", "whole", "streak", "wait", "accepted", "rejected"):
            getattr(self, name).copy_(state[name])
        self.kept = None if state["kept"] is None else state["kept"].clone()
