"""Finite-horizon regression (ESN_lr, thesis Algorithm 3): windowed least squares on
finite-horizon returns, refitted every ``fit_every`` steps from sufficient statistics."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from torch_esn import PackedGram, RidgeStatistics, checks

from ..critics.protocol import LinearReadoutCritic, require
from .exploration import Exploration
from .rows import RowBuffer
from .windowed_fit import WindowedFitTrainer


def finite_horizon_targets(
    rewards: torch.Tensor, dones: torch.Tensor, horizon: int, gamma: float = 1.0
) -> tuple[torch.Tensor, torch.Tensor]:
    r"""Finite-horizon returns :math:`\hat Q(t) = \sum_{k=1}^{h} \gamma^{k-1} r(t+k)`
    that stop at the end of the episode (Algorithm 3). Rewards after an episode's end
    count 0: summing across a reset, as a literal ``rowSums(embed(...))`` would, erases
    the only signal the goal gives.

    Args:
        rewards, dones: (T, B); ``rewards[t]`` and ``dones[t]`` belong to the transition
            that follows the action taken at row t.

    Returns:
        ``(targets, complete)``, (T, B): the returns, and whether each row's horizon is
        fully observed (h rows ahead exist, or the episode ends within them).
    """
    T = rewards.shape[0]
    targets = torch.zeros_like(rewards)
    alive = torch.ones_like(rewards, dtype=torch.bool)  # the episode has not ended yet
    complete = torch.zeros_like(alive)
    discount = 1.0
    for k in range(horizon):
        if k >= T:
            break
        r = torch.zeros_like(rewards)
        r[: T - k] = rewards[k:]
        d = torch.zeros_like(alive)
        d[: T - k] = dones[k:]
        observed = torch.zeros_like(alive)
        observed[: T - k] = True
        targets = targets + torch.where(alive & observed, discount * r, 0.0)
        complete |= alive & observed & d
        alive = alive & ~d
        discount *= gamma
    rows = torch.arange(T, device=rewards.device)[:, None]
    complete |= rows + horizon <= T  # all h rewards observed
    return targets, complete


class FiniteHorizonTrainer(WindowedFitTrainer):
    """ESN_lr, Algorithm 3: windowed least squares on finite-horizon returns.

    Each step records the committed features z(t), the reward, the done flag and the random
    flag. Every ``fit_every`` steps the rows whose horizon is now complete are turned into
    one block of sufficient statistics (random-action rows weighted 0) and pushed into a
    sliding :class:`~torch_esn.WindowedStatistics` of ``window`` steps; the readout is
    refitted from the window's total, costing O(F³), not O(window·F²).

    Options beyond the thesis:
    ``fit_random`` keeps random-action rows in the fit (their returns are honest samples
    of the behaviour policy, and the only rows showing non-greedy actions);
    ``standardize`` puts ``ridge`` on standardised features
    (:meth:`torch_esn.RidgeStatistics.solve`).

    Memory: each trial keeps ``window / fit_every`` blocks of F'² statistics (F' = F + 1):
    105 MB for the Acrobot critic's 808 features and a 20k window, 16 GB for 150 trials.
    ``statistics="packed"`` keeps the blocks waiting to leave the window as float32 upper
    triangles (:class:`torch_esn.PackedGram`, 26 MB per Acrobot trial, reserved at the
    first fit); the running total stays float64, and each new block is computed in float64
    a few trials at a time straight into the window
    (:meth:`torch_esn.WindowedStatistics.push_parts`), so no float64 block of all trials
    exists beside it (5.3 MB per Acrobot trial). ``row_dtype=torch.float32`` keeps the rows
    waiting for their horizon in float32 (half of 7.8 MB per Acrobot trial); their
    statistics are still accumulated in float64.

    ``window_shape="exponential"`` forgets instead of sliding: every refit multiplies the
    statistics by λ = 1 − ``fit_every`` / ``window`` before adding the new block
    (:class:`torch_esn.DecayingStatistics`), so a row of age k refits weighs λ^k and the
    weights sum to ``window`` rows, as the sliding window's do. Only the float64 total is
    kept (5.3 MB per Acrobot trial, against 53 MB of packed blocks for a sliding 40k
    window); ``statistics`` does not apply to it.

    ``product_dtype=torch.float32`` computes each new block's products (the Gram of
    ``fit_every`` rows) in float32 on rows centred on their mean, assembled in float64
    (:meth:`torch_esn.RidgeStatistics.from_data`): about twice as fast on a CPU, and
    rounded relative to the rows' spread. On Acrobot it learns measurably worse (150
    trials: 5.88 against 7.18 goals per 1000 steps): the fits are sensitive to rounding
    that the window carries for ``window / fit_every`` refits. The default, None, computes
    in the critic's dtype.

    ``select_readouts=True`` makes every refit a proposal
    (:class:`rl.trainers.selection.ReadoutSelection`): its readout is kept only if its
    first whole greedy episode (one without a random action) reaches the goal in no more
    steps than the readout it replaced took, and is replaced by that one as soon as it has
    taken more. From a fixed start with deterministic dynamics (chapter 6's two problems),
    one greedy episode is the policy's exact cost, so the greedy policy never gets worse
    while the goal stays; the rejected proposals' steps count as every other step does.
    While ε > 0 only the episodes without a random action judge (at ε = 0.005 most of
    Acrobot's do, at ε = 0.1 almost none). What is kept is forgotten whenever a shaping
    schedule moves the goal. ``select_readouts="backoff"``: after k proposals rejected in a
    row, the next 2^k − 1 refits are undone unproposed (a rejected proposal costs the steps
    it runs past the kept length; see :class:`rl.trainers.selection.ReadoutSelection`).
    """

    def __init__(
        self,
        env,
        critic,
        exploration: Exploration,
        *,
        horizon: int = 20,
        window: int = 50_000,
        fit_every: int = 1000,
        gamma: float = 1.0,
        ridge: float = 0.0,
        standardize: bool = False,
        fit_random: bool = False,
        statistics: str = "exact",
        window_shape: str = "sliding",
        row_dtype: torch.dtype | None = None,
        product_dtype: torch.dtype | None = None,
        select_readouts: bool | str = False,
        seed: int | Sequence[int] = 0,
        writer=None,
        step_threads: int | None = 1,
    ) -> None:
        if select_readouts not in (False, True, "backoff"):
            raise ValueError(
                f"select_readouts must be False, True or 'backoff', got {select_readouts!r}"
            )
        require(critic, LinearReadoutCritic, "FiniteHorizonTrainer")
        horizon = checks.positive_int("horizon", horizon)
        fit_every = checks.positive_int("fit_every", fit_every)
        gamma = checks.finite_number("gamma", gamma, minimum=0.0, maximum=1.0)
        ridge = checks.finite_number("ridge", ridge, minimum=0.0)
        super().__init__(env, critic, exploration, seed, writer, step_threads=step_threads)
        self.horizon, self.fit_every, self.gamma, self.ridge = horizon, fit_every, gamma, ridge
        self.standardize, self.fit_random = standardize, fit_random
        if statistics not in ("exact", "packed"):
            raise ValueError(f"statistics must be 'exact' or 'packed', got {statistics!r}")
        store = PackedGram() if statistics == "packed" else None
        self.window = self._make_window(window, fit_every, window_shape, store=store)
        dtype, device = critic.readout.weight.dtype, critic.readout.weight.device
        if row_dtype not in (None, torch.float32, torch.float64):
            raise ValueError(
                f"row_dtype must be None, torch.float32 or torch.float64, got {row_dtype!r}"
            )
        self.row_dtype = row_dtype or dtype
        if product_dtype not in (None, torch.float32, torch.float64):
            raise ValueError(
                f"product_dtype must be None, torch.float32 or torch.float64, got {product_dtype!r}"
            )
        self.product_dtype, self.statistics_dtype = product_dtype or dtype, dtype
        # a population critic (rl.critics.VotingCritic) keeps P members' features per trial;
        # a mixture critic (rl.critics.MixtureCritic) has K readouts per trial, each fitted
        # on the rows its gate assigned to it
        layout = critic.statistics_layout
        self.population, self.components = layout.population, layout.components
        z_shape = (
            (critic.num_features,)
            if self.population == 1
            else (self.population, critic.num_features)
        )
        if self.components > 1 and self.population > 1:
            raise ValueError("a population of mixture critics is not supported")
        if self.components > 1 and self.row_dtype != dtype:
            raise ValueError(
                "a mixture critic's rows keep the critic's dtype (its gate relabels them): "
                f"row_dtype={row_dtype} is not supported with it"
            )
        fields = {
            "z": (z_shape, self.row_dtype),
            "reward": ((), dtype),
            "done": ((), torch.bool),
            "random": ((), torch.bool),
            **self._gate_fields(critic, dtype),
        }
        self.buffer = RowBuffer(env.num_envs, fit_every + horizon, fields, device)
        if select_readouts:
            self._select_readouts(critic, backoff=select_readouts == "backoff")

    def _fit(self, step: int | None) -> None:
        rows = self.buffer.rows()  # (T, B, ·)
        z, rewards, dones, random = rows["z"], rows["reward"], rows["done"], rows["random"]
        targets, _ = finite_horizon_targets(rewards, dones, self.horizon, self.gamma)
        # Rows whose h following steps are all observed. (A row whose episode ended sooner
        # is complete earlier, but waiting for the common prefix keeps every trial's
        # blocks, and so its fits, independent of the other trials.)
        ready = max(0, self.buffer.len - self.horizon + 1)
        if ready == 0:
            return
        weight = None if self.fit_random else (~random[:ready]).to(z.dtype).mT
        rows, targets = z[:ready].transpose(0, 1), targets[:ready].mT  # (B, ready, ·), views
        if self.population > 1:  # member p of trial b is instance b·P + p, on b's returns
            P = self.population
            rows = rows.transpose(1, 2).reshape(-1, ready, rows.shape[-1])
            targets = targets.repeat_interleave(P, 0)
            weight = None if weight is None else weight.repeat_interleave(P, 0)
        if self.components > 1:
            self.window.push(self._component_statistics(rows, targets, weight, ready))
        else:
            # a slice of trials at a time: a packed window takes each straight into its
            # total and reserved memory, so no float64 block of all trials (400 MB for 75
            # Acrobot trials) exists beside it; an exact window assembles the block
            parts = RidgeStatistics.parts_from_data(
                rows,
                targets.unsqueeze(-1),
                weight,
                bias=self.critic.readout.bias is not None,
                dtype=self.statistics_dtype,
                product_dtype=self.product_dtype,
            )
            self.window.push_parts(parts, rows.shape[0])
        self.buffer.drop(ready)
        self.critic.fit_readout(self.window.total, ridge=self.ridge, standardize=self.standardize)
        if self.writer is not None and step is not None:
            total = self.window.total
            residual = total.residual(self.critic.readout.coefficients().detach())[..., 0]
            per_row = residual / total.count.clamp(min=1)
            self.writer.add_scalar("train/fit_residual", float(per_row.mean()), step)

    def _statistics(self, rows, targets, weight) -> RidgeStatistics:
        """One block of statistics: rows (E, T, F), targets (E, T), weights (E, T) or None."""
        return RidgeStatistics.from_data(
            rows,
            targets.unsqueeze(-1),
            weight,
            instances=rows.shape[0],
            bias=self.critic.readout.bias is not None,
            dtype=self.statistics_dtype,
            product_dtype=self.product_dtype,
            batch_invariant=True,  # on one thread, a trial's fits do not depend on its batch
        )

    def _component_statistics(self, rows, targets, weight, ready: int) -> RidgeStatistics:
        """A mixture critic's block: per trial b and component k (instance b·K + k) the
        statistics of the rows its gate assigned to k. When the gate is due, it is (re)fitted
        on this block first, every buffered row is relabelled, and the window restarts (its
        blocks were partitioned by the old gate)."""
        critic, K = self.critic, self.components
        stored = self.buffer.rows()
        if critic.gate_due():
            self._refit_gate(
                stored["z"].transpose(0, 1), stored["gate_extra"].transpose(0, 1), ready
            )
        labels = self.buffer["component"][:ready].mT  # (B, ready)
        base = torch.ones_like(targets) if weight is None else weight
        blocks = [self._statistics(rows, targets, base * (labels == k)) for k in range(K)]
        return RidgeStatistics(
            *(
                torch.stack([getattr(b, name) for b in blocks], 1).flatten(0, 1)
                for name in ("gram", "cross", "target_power", "count")
            ),
            bias=blocks[0].bias,
        )
