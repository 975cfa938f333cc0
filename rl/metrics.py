"""Learning-performance records: escapes (goals) per 1000 steps, steps per goal, and the
per-trial summaries of the thesis's Tables 5.1 and 5.2."""

from __future__ import annotations

import torch


class EscapeRecorder:
    """Counts goals per trial and closes a record every ``every`` steps.

    ``update(terminated)`` once per step with the (B,) goal flags; ``records`` is then a
    (R, B) tensor of goals per ``every`` steps (EPT when every = 1000).
    """

    def __init__(self, num_trials: int, every: int = 1000) -> None:
        self.every = every
        self.count = torch.zeros(num_trials, dtype=torch.int64)
        self.steps = 0
        self._records: list[torch.Tensor] = []

    def update(self, terminated: torch.Tensor) -> torch.Tensor | None:
        """Count this step's goals; returns the closed record (B,) when one closes."""
        self.count += terminated.to("cpu", torch.int64)
        self.steps += 1
        if self.steps % self.every:
            return None
        record, self.count = self.count.clone(), torch.zeros_like(self.count)
        self._records.append(record)
        return record

    @property
    def records(self) -> torch.Tensor:
        if not self._records:
            return torch.zeros(0, len(self.count), dtype=torch.int64)
        return torch.stack(self._records)

    def state_dict(self) -> dict:
        return {"count": self.count.clone(), "steps": self.steps, "records": self.records}

    def load_state_dict(self, state: dict) -> None:
        self.count, self.steps = state["count"].clone(), int(state["steps"])
        self._records = list(state["records"].unbind(0))


class EpisodeRecorder:
    """The length of every episode that ends, and whether it reached the goal, per trial.

    ``update(done, terminated, lengths)`` once per step with the (B,) episode-end and goal
    flags and the (B,) steps each trial's episode has taken, this step included. Goal
    records (:class:`EscapeRecorder`) say how often a trial reached the goal; these say how:
    a greedy policy on a deterministic start repeats one episode until a refit changes it,
    so a trial's episodes show its settled policies and the refits that broke them
    (:func:`settled_steps_per_goal`).
    """

    def __init__(self, num_trials: int) -> None:
        self.num_trials = num_trials
        self._trial: list[torch.Tensor] = []
        self._length: list[torch.Tensor] = []
        self._goal: list[torch.Tensor] = []

    def update(self, done: torch.Tensor, terminated: torch.Tensor, lengths: torch.Tensor) -> None:
        if done.shape != (self.num_trials,):
            raise ValueError(f"done must have shape ({self.num_trials},), got {tuple(done.shape)}")
        ended = done.nonzero().flatten()
        if len(ended) == 0:
            return
        self._trial.append(ended.cpu())
        self._length.append(lengths[ended].to("cpu", torch.int64))
        self._goal.append(terminated[ended].cpu())

    def _columns(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        if not self._trial:
            empty = torch.zeros(0, dtype=torch.int64)
            return empty, empty, torch.zeros(0, dtype=torch.bool)
        return torch.cat(self._trial), torch.cat(self._length), torch.cat(self._goal)

    def per_trial(self, goals_only: bool = False) -> list[list[int]]:
        """Each trial's episode lengths in the order they ended (those that reached the
        goal only, with ``goals_only``)."""
        trial, length, goal = self._columns()
        keep = goal if goals_only else torch.ones_like(goal)
        return [length[(trial == b) & keep].tolist() for b in range(self.num_trials)]

    def state_dict(self) -> dict:
        trial, length, goal = self._columns()
        return {"num_trials": self.num_trials, "trial": trial, "length": length, "goal": goal}

    def load_state_dict(self, state: dict) -> None:
        if int(state["num_trials"]) != self.num_trials:
            raise ValueError(
                f"the state records {int(state['num_trials'])} trials, this recorder "
                f"{self.num_trials}"
            )
        self._trial, self._length, self._goal = [state["trial"]], [state["length"]], [state["goal"]]


def settled_steps_per_goal(goal_lengths: list[list[int]]) -> dict[str, float]:
    """Where a segment's steps per goal went: the mean over trials of goals per 1000 steps
    (EPT) had every goal episode of a trial taken its median length (the lower middle one:
    the policy it settled on, without the refits that broke it for a while) and its
    shortest (the best policy it held), as steps per goal 1000 / mean EPT.
    ``goal_lengths``: per trial, the lengths of its goal episodes
    (:meth:`EpisodeRecorder.per_trial` with ``goals_only``); a trial without one counts 0
    goals.

    Returns ``{"median": ..., "shortest": ...}`` in steps per goal (inf if no trial reached
    the goal)."""
    if not goal_lengths:
        raise ValueError("goal_lengths must hold at least one trial, got none")
    lengths = [torch.tensor(t, dtype=torch.float64) for t in goal_lengths]
    result = {}
    for name, pick in (("median", torch.median), ("shortest", torch.min)):
        ept = [1000.0 / float(pick(t)) if len(t) else 0.0 for t in lengths]
        mean = sum(ept) / len(ept)
        result[name] = 1000.0 / mean if mean > 0 else float("inf")
    return result


def final_five(records: torch.Tensor) -> torch.Tensor:
    """Per trial, the mean of the last five records (R, B) → (B,) float64."""
    if records.shape[0] < 5:
        raise ValueError(f"need at least five records, got {records.shape[0]}")
    return records[-5:].double().mean(0)


def steps_per_goal(ept: torch.Tensor) -> torch.Tensor:
    """1000 / EPT (inf where no goal was reached)."""
    return 1000.0 / ept.double()


def compare(a: torch.Tensor, b: torch.Tensor) -> dict[str, float]:
    """Is the mean of per-trial scores ``a`` above that of ``b``? Welch's unequal-variance
    t-test (two-sided, scipy) and the Mann–Whitney U test (two-sided; no normality
    assumption), with the difference of means and its 95 % confidence interval."""
    from scipy import stats

    a, b = a.double().cpu().numpy(), b.double().cpu().numpy()
    if len(a) < 2 or len(b) < 2:
        raise ValueError(f"need at least two trials per group, got {len(a)} and {len(b)}")
    welch = stats.ttest_ind(a, b, equal_var=False)
    interval = welch.confidence_interval(0.95)
    return dict(
        difference=float(a.mean() - b.mean()),
        low=float(interval.low),
        high=float(interval.high),
        welch_p=float(welch.pvalue),
        mann_whitney_p=float(stats.mannwhitneyu(a, b, alternative="two-sided").pvalue),
    )


def compare_paired(a: torch.Tensor, b: torch.Tensor) -> dict[str, float]:
    """Is ``a`` above ``b`` where entry i of both is the same unit (a trial's seed, a
    reservoir draw)? The mean difference and its standard error, the paired t-test and
    Wilcoxon's signed-rank test (both two-sided, scipy)."""
    from scipy import stats

    a, b = a.double().cpu().numpy(), b.double().cpu().numpy()
    if a.shape != b.shape or a.ndim != 1 or len(a) < 2:
        raise ValueError(
            f"need two equally long 1-D score vectors of at least two units, got shapes "
            f"{a.shape} and {b.shape}"
        )
    d = a - b
    mean, spread = float(d.mean()), float(d.std(ddof=1))
    if spread == 0.0:  # every difference the same: t is 0 or infinite
        t_p = 1.0 if mean == 0.0 else 0.0
    else:
        t_p = float(stats.ttest_rel(a, b).pvalue)
    return dict(
        difference=mean,
        standard_error=spread / len(d) ** 0.5,
        t_p=t_p,
        wilcoxon_p=1.0 if not d.any() else float(stats.wilcoxon(a, b).pvalue),
    )
