"""The trainers that refit a readout from windows of sufficient statistics: rows recorded
per step, turned into a block of statistics every ``fit_every`` steps, pushed into a sliding
or exponential window and solved (ESN_lr and LSTD-Q(λ))."""

from __future__ import annotations

import torch

from torch_esn import DecayingStatistics, RidgeStatistics, WindowedStatistics, checks
from torch_esn.threads import threads

from ..critics.protocol import GatedCritic, LinearReadoutCritic, require
from .loop import TrainingLoop
from .selection import ReadoutSelection


class WindowedFitTrainer(TrainingLoop):
    """A trainer that records a row per step in ``self.buffer`` (a :class:`RowBuffer` with
    fields among z, reward, goal, done, random), turns rows into a block of statistics for
    ``self.window`` (sliding or exponential, :meth:`_make_window`) every ``fit_every`` steps
    and refits the readout from it: ESN_lr (:class:`FiniteHorizonTrainer`) and LSTD-Q(λ)
    (:class:`LSTDTrainer`). Subclasses set ``buffer``, ``window`` and ``fit_every`` and
    write :meth:`_fit`; a subclass keeps a mixture critic's gate fields with
    :meth:`_gate_fields`. :meth:`_select_readouts` makes the refits proposals judged by
    their greedy episodes (:class:`ReadoutSelection`)."""

    _row_gate = None  # a gated critic's row_gate, resolved once, if the buffer stores it

    def _select_readouts(self, critic, backoff: bool = False) -> None:
        """Judge every refit by its first whole greedy episode (no random action) and keep
        it only if that episode is no longer than the replaced readout's
        (:class:`ReadoutSelection`); forget what is kept whenever the goal moves."""
        if not isinstance(critic, LinearReadoutCritic):
            raise ValueError(
                f"select_readouts needs a critic with a linear readout, got {type(critic).__name__}"
            )
        layout = critic.statistics_layout
        if layout.components > 1:
            raise ValueError("select_readouts does not support a mixture critic's readouts")
        if layout.fit_records:  # e.g. rule='fit' voting: its fit records would be the proposal's
            raise ValueError(
                "select_readouts does not support rule='fit' voting: the members' fit records "
                "would not follow a restored readout"
            )
        self.selection = ReadoutSelection(
            self.env.num_envs, layout.population, self.env.device, backoff=backoff
        )

    def _restore_readouts(self, trials: torch.Tensor) -> None:
        if bool(trials.any()):
            readout = self.critic.readout
            readout.set_coefficients(self.selection.restore(readout.coefficients(), trials))

    def _episodes_ended(self, done, goal, lengths) -> None:
        if self.selection is not None:
            self._restore_readouts(self.selection.episode_ends(done, goal, lengths))

    def _shaping_changed(self) -> None:
        if self.selection is not None:
            self.selection.forget()

    @staticmethod
    def _make_window(
        window: int, fit_every: int, shape: str, kind: type = RidgeStatistics, store=None
    ):
        """The statistics of the last ``window`` steps, refitted every ``fit_every``:
        ``shape="sliding"`` keeps ``window // fit_every`` blocks (:class:`WindowedStatistics`,
        stored by ``store``); ``"exponential"`` weighs a block of age k refits by λ^k,
        λ = 1 − fit_every / window, so the weights sum to ``window`` rows
        (:class:`DecayingStatistics`: one total, no blocks)."""
        window = checks.positive_int("window", window)
        if shape == "sliding":
            if window < fit_every:
                raise ValueError(
                    f"a sliding window needs window >= fit_every (at least one block), got "
                    f"window={window} and fit_every={fit_every}"
                )
            return WindowedStatistics(window // fit_every, kind=kind, store=store)
        if shape == "exponential":
            if not window > fit_every:
                raise ValueError(
                    f"an exponential window needs window > fit_every, got window={window} "
                    f"and fit_every={fit_every}"
                )
            return DecayingStatistics(1.0 - fit_every / window, kind=kind)
        raise ValueError(f"window_shape must be 'sliding' or 'exponential', got {shape!r}")

    def _gate_fields(self, critic, dtype) -> dict:
        """The row fields a mixture critic's gate needs (its component and what its gate
        saw besides z), {} for a critic of one component; remembers the critic's
        ``row_gate``."""
        if critic.statistics_layout.components == 1:
            return {}
        critic = require(critic, GatedCritic, f"{type(self).__name__} with components > 1")
        self._row_gate = critic.row_gate
        return {"component": ((), torch.int64), "gate_extra": ((critic.gate_extra_size,), dtype)}

    def _refit_gate(self, z: torch.Tensor, extra: torch.Tensor, ready: int) -> torch.Tensor:
        """Refit a mixture critic's gate on the first ``ready`` buffered rows z (B, T, F)
        with their gate extras (B, T, E), relabel every buffered row and restart the window
        (its statistics belong to the old partition); returns the new labels (B, T)."""
        self.critic.fit_gate(z[:, :ready], extra[:, :ready])
        labels = self.critic.components_of(z, extra)
        self.buffer["component"][:] = labels.mT
        self.window.clear()
        return labels

    def restart(self) -> torch.Tensor:
        # A stage repetition ends every open episode: mark the last recorded row done.
        if self.buffer.len:
            self.buffer["done"][-1] = True
        if self.selection is not None:  # the cut episodes judge nothing
            self.selection.forget()
        return super().restart()

    def step(self, step: int, obs: torch.Tensor) -> torch.Tensor:
        q = self.critic.q_values(obs)
        action, random = self.choose(q, step)
        selecting = self.selection is not None
        if selecting:  # before the step: an episode ending with a random action judges nothing
            self.selection.explored(random)
        z = self.critic.commit(action)
        next_obs, reward, terminated, done = self.env_step(step, action)
        if selecting:
            self._restore_readouts(self.selection.overran(self.episode_steps))
        # the buffer keeps the fields it has (the finite-horizon one has no goal column)
        gate = {} if self._row_gate is None else self._row_gate()
        self.buffer.append(z=z, reward=reward, goal=terminated, done=done, random=random, **gate)
        if (step + 1) % self.fit_every == 0:
            if selecting:
                self.selection.before_fit(self.critic.readout.coefficients())
            self.fit(step + 1)
            if selecting:  # a refit the backoff lets pass is undone at once
                self._restore_readouts(self.selection.after_fit(self.episode_steps))
        return next_obs

    def fit(self, step: int | None = None) -> None:
        """Turn the rows that are ready into a block and refit the readout (on torch's
        thread count: the fits are the large operations)."""
        with threads(self.large_threads):
            self._fit(step)

    def _fit(self, step: int | None) -> None:
        raise NotImplementedError

    def _trainer_state(self) -> dict:
        state = {"buffer": self.buffer.state_dict(), "window": self.window.state_dict()}
        if self.selection is not None:
            state["selection"] = self.selection.state_dict()
        return state

    def _load_trainer_state(self, state: dict) -> None:
        self.buffer.load_state_dict(state["buffer"])
        self.window.load_state_dict(state["window"])
        if self.selection is not None:
            self.selection.load_state_dict(state["selection"])
