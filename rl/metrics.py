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
        if goals_only:
            trial, length = trial[goal], length[goal]
        order = torch.argsort(trial, stable=True)  # by trial, each in the order they ended
        counts = torch.bincount(trial, minlength=self.num_trials).tolist()
        return [part.tolist() for part in length[order].split(counts)]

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


def settled_ept(goal_lengths: list[list[int]], pick: str = "median") -> torch.Tensor:
    """Per trial, the goals per 1000 steps (EPT) had every goal episode taken its median
    length (``pick="median"``, the lower middle one: the policy the trial settled on) or
    its shortest (``"shortest"``: the best policy it held); 0 for a trial without one.
    ``goal_lengths``: per trial, the lengths of its goal episodes
    (:meth:`EpisodeRecorder.per_trial` with ``goals_only``). Returns (B,) float64."""
    choose = {"median": torch.median, "shortest": torch.min}
    if pick not in choose:
        raise ValueError(f"pick must be 'median' or 'shortest', got {pick!r}")
    lengths = [torch.tensor(t, dtype=torch.float64) for t in goal_lengths]
    return torch.tensor(
        [1000.0 / float(choose[pick](t)) if len(t) else 0.0 for t in lengths],
        dtype=torch.float64,
    )


def settled_steps_per_goal(goal_lengths: list[list[int]]) -> dict[str, float]:
    """Where a segment's steps per goal went: 1000 / the mean over trials of
    :func:`settled_ept` — had every goal episode of a trial taken its median length (the
    policy it settled on, without the refits that broke it for a while) and its shortest
    (the best policy it held). A trial without a goal episode counts 0 goals.

    Returns ``{"median": ..., "shortest": ...}`` in steps per goal (inf if no trial reached
    the goal)."""
    if not goal_lengths:
        raise ValueError("goal_lengths must hold at least one trial, got none")
    result = {}
    for pick in ("median", "shortest"):
        mean = float(settled_ept(goal_lengths, pick).mean())
        result[pick] = 1000.0 / mean if mean > 0 else float("inf")
    return result


def two_way_variance(table: torch.Tensor, confidence: float = 0.95) -> dict[str, dict]:
    """How much of a score's variance each of two crossed factors explains: the two-way
    analysis of variance without replication of an (R, E) table whose entry (r, e) is the
    one unit run at level r of the row factor and level e of the column factor (e.g.
    reservoir draw × exploration stream; each pair a deterministic trial).

    With grand mean m, row means r̄ and column means ē, the sums of squares
    SS_rows = E Σ (r̄ − m)², SS_columns = R Σ (ē − m)², SS_pair = SS_total − SS_rows −
    SS_columns (what neither factor explains additively: their interaction), on R − 1,
    E − 1 and (R − 1)(E − 1) degrees of freedom; F = MS_factor / MS_pair (scipy's F
    distribution for p). Variance components (method of moments, clipped at 0):
    σ²_rows = (MS_rows − MS_pair) / E, σ²_columns = (MS_columns − MS_pair) / R, σ²_pair =
    MS_pair; each factor's share is its component over their sum, with an upper bound at
    ``confidence`` (from the F distribution of F / (1 + E σ²_rows / σ²_pair), the share
    that bound's ratio would give alone beside the pair).

    Returns ``{"rows": ..., "columns": ..., "pair": ...}``; the factors' entries hold
    ``F``, ``df``, ``p``, ``share`` and ``share_upper``, the pair's ``share`` and ``df``.
    """
    from scipy import stats

    y = torch.as_tensor(table, dtype=torch.float64)
    if y.ndim != 2 or min(y.shape) < 2 or not bool(torch.isfinite(y).all()):
        raise ValueError(
            f"table must be a finite (R, E) table with R, E >= 2, got shape {tuple(y.shape)}"
        )
    R, E = y.shape
    m = y.mean()
    ss = {"rows": E * ((y.mean(1) - m) ** 2).sum(), "columns": R * ((y.mean(0) - m) ** 2).sum()}
    ss_pair = ((y - m) ** 2).sum() - ss["rows"] - ss["columns"]
    df = {"rows": R - 1, "columns": E - 1}
    df_pair = (R - 1) * (E - 1)
    ms_pair = float(ss_pair) / df_pair
    if ms_pair <= 1e-12 * float(((y - m) ** 2).mean()):
        raise ValueError("the table is additive to rounding: no variance is left to test against")
    per_unit = {"rows": E, "columns": R}  # units behind one level's mean
    components, result = {}, {}
    for name in ("rows", "columns"):
        ms = float(ss[name]) / df[name]
        F = ms / ms_pair
        low = stats.f.ppf(1 - confidence, df[name], df_pair)
        ratio_upper = max(0.0, (F / low - 1) / per_unit[name])
        components[name] = max(0.0, (ms - ms_pair) / per_unit[name])
        result[name] = dict(
            F=F,
            df=(df[name], df_pair),
            p=float(stats.f.sf(F, df[name], df_pair)),
            share_upper=float(ratio_upper / (1 + ratio_upper)),
        )
    total = components["rows"] + components["columns"] + ms_pair
    for name in ("rows", "columns"):
        result[name]["share"] = components[name] / total
    result["pair"] = dict(share=ms_pair / total, df=df_pair)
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
