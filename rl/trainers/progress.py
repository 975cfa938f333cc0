"""A plain-text progress report for :meth:`rl.trainers.TrainingLoop.add_callback`: no
dependency, one line every few thousand steps."""

from __future__ import annotations

import sys
import time


class ProgressPrinter:
    """Print ``step k / total (p %): g goals per 1000 steps, elapsed, ~left`` every
    ``every`` steps of a trainer's run (its goals averaged over the trials, over the last
    ``log_every`` steps; the time left extrapolated from the pace since the printer was
    made, at step ``start_step``: a resumed run's step count).

    Use: ``trainer.add_callback(ProgressPrinter(steps))`` just before ``trainer.run``.
    """

    def __init__(
        self,
        total: int,
        every: int = 10_000,
        stream=None,
        label: str = "",
        start_step: int = 0,
    ) -> None:
        if isinstance(total, bool) or not isinstance(total, int) or total <= 0:
            raise ValueError(f"total must be a positive integer, got {total!r}")
        if isinstance(every, bool) or not isinstance(every, int) or every <= 0:
            raise ValueError(f"every must be a positive integer, got {every!r}")
        self.total, self.every, self.label = total, every, label
        self.stream = sys.stdout if stream is None else stream
        self.start, self.first_step = time.perf_counter(), start_step

    def __call__(self, step: int, record) -> None:
        if step % self.every and step != self.total:
            return
        elapsed = time.perf_counter() - self.start
        pace = elapsed / max(1, step - self.first_step)
        left = pace * (self.total - step)
        goals = float(record.double().mean())
        prefix = f"{self.label}: " if self.label else ""
        print(
            f"{prefix}step {step:>7} / {self.total} ({100 * step / self.total:3.0f} %): "
            f"{goals:.2f} goals per 1000 steps, {elapsed:.0f} s, ~{left:.0f} s left",
            file=self.stream,
            flush=True,
        )
