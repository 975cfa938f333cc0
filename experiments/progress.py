"""A progress bar over a run's steps: steps done, the latest goals per 1000 steps, the
time left (tqdm, the ``progress`` extra)."""

from __future__ import annotations


class ProgressBar:
    """While the ``with`` block trains ``run`` (an :class:`experiments.problems.Run`),
    show its steps, its trials' mean goals per 1000 steps over the last 1000 and the time
    left, at terminal line ``position`` (one bar per worker process; None: no bar)."""

    def __init__(self, run, description: str, position: int | None = 0) -> None:
        self.run, self.description, self.position = run, description, position
        self.bar = None

    def __enter__(self) -> ProgressBar:
        if self.position is None:
            return self
        try:
            from tqdm import tqdm
        except ImportError as error:  # pragma: no cover - depends on the environment
            raise ImportError(
                "progress bars need tqdm: pip install 'torch-esn[progress]'"
            ) from error
        trainer = self.run.trainer
        self.bar = tqdm(
            total=self.run.problem.steps,
            initial=trainer.step_count,
            desc=self.description,
            position=self.position,
            unit="step",
            unit_scale=True,
            leave=False,
            dynamic_ncols=True,
        )
        trainer.add_callback(self._update)
        return self

    def _update(self, step: int, record) -> None:
        self.bar.update(step - self.bar.n)
        per_1000 = 1000 * float(record.double().mean()) / self.run.trainer.log_every
        self.bar.set_postfix_str(f"{per_1000:.2f} goals/1000 steps", refresh=False)

    def __exit__(self, *exc) -> None:
        if self.bar is not None:
            self.run.trainer.callbacks.remove(self._update)
            self.bar.close()
