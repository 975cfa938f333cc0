"""Statistics over a sliding window of row blocks, and compact storage for the blocks.

A readout refitted every few steps on the last W rows (the finite-horizon trainer of ch. 4,
Algorithm 3) needs the statistics of those rows only: the window adds the newest block and
subtracts the one that leaves, so a refit costs a solve, not a pass over W rows.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque

import torch

from . import _checks
from .statistics import RidgeStatistics, _instance_chunks


class WindowedStatistics:
    """Statistics of the last ``blocks`` pushed row blocks (a sliding window).

    ``push`` adds the newest block's statistics and subtracts the one that leaves the
    window, so a refit over a window of W rows costs O(F³) for the solve, not O(W·F²).
    To keep rounding from accumulating, the total is re-summed from the stored blocks
    once per ``blocks`` pushes. Any additive statistics work (a dataclass of tensors with
    ``+`` and ``−``); ``kind`` names the class, for :meth:`load_state_dict`.

    ``store`` decides how the blocks waiting to leave are kept: as they are (default), or
    compressed, e.g. :class:`PackedGram` — the Gram's upper triangle in float32, a quarter
    of the memory — while the running total stays exact in float64 (only the subtraction of
    a leaving block, and the periodic re-sum, see the stored copies).
    """

    def __init__(self, blocks: int, kind: type = RidgeStatistics, store=None) -> None:
        self.blocks = _checks.positive_int("blocks", blocks)
        self.kind = kind
        self.store = store if store is not None else _Exact(kind)
        self._window: deque[dict] = deque()
        self._total = None
        self._pushes = 0

    def push(self, block) -> None:
        # The total is updated in place and leaving blocks are subtracted a slice of
        # instances at a time, so the window needs no full-size temporaries beyond the
        # new block itself (150 Acrobot trials hold 0.8 GB per float64 Gram).
        self._window.append(self.store.pack(block))
        if self._total is None:
            self._total = _copy(block)
        else:
            _add_into(self._total, block)
        if len(self._window) > self.blocks:
            self.store.add_into(self._total, self._window.popleft(), alpha=-1.0)
        self._pushes += 1
        if self._pushes % self.blocks == 0:
            _zero(self._total)
            for stored in self._window:
                self.store.add_into(self._total, stored)

    def __len__(self) -> int:
        return len(self._window)

    def clear(self) -> None:
        """Forget every block (a readout whose rows are re-partitioned starts afresh)."""
        self._window.clear()
        self._total = None
        self._pushes = 0

    def nbytes(self) -> int:
        """Memory held by the stored blocks and the total, in bytes."""

        def size(values):
            return sum(t.element_size() * t.numel() for t in values if isinstance(t, torch.Tensor))

        total = 0 if self._total is None else size(dataclasses.asdict(self._total).values())
        return total + sum(size(stored.values()) for stored in self._window)

    def state_dict(self) -> dict:
        """The window's blocks and running total, as tensors (``torch.load(weights_only=
        True)`` reads it back)."""
        total = None if self._total is None else dataclasses.asdict(self._total)
        return {
            "blocks": self.blocks,
            "pushes": self._pushes,
            "window": list(self._window),
            "total": total,
        }

    def load_state_dict(self, state: dict) -> None:
        if int(state["blocks"]) != self.blocks:
            raise ValueError(
                f"the state holds a window of {state['blocks']} blocks, not {self.blocks}"
            )
        self._window = deque(state["window"])
        self._total = None if state["total"] is None else self.kind(**state["total"])
        self._pushes = int(state["pushes"])

    @property
    def total(self):
        if self._total is None:
            raise ValueError("no block has been pushed yet")
        return self._total


class _Exact:
    """Blocks kept as they are (as a dict of their fields)."""

    def __init__(self, kind: type) -> None:
        self.kind = kind

    def pack(self, block) -> dict:
        return {f.name: getattr(block, f.name) for f in dataclasses.fields(block)}

    def unpack(self, stored: dict):
        return self.kind(**stored)

    def add_into(self, total, stored: dict, alpha: float = 1.0) -> None:
        _add_into(total, self.unpack(stored), alpha)


class PackedGram:
    """Keeps :class:`RidgeStatistics` blocks with the Gram matrix as its upper triangle in
    ``dtype`` (float32: a quarter of a float64 square), the rest as is. For F' features a
    block then takes F'(F' + 1)/2 · 4 bytes per instance instead of F'² · 8: 1.3 MB instead
    of 5.2 MB for F' = 809."""

    def __init__(self, dtype: torch.dtype = torch.float32) -> None:
        self.dtype = dtype

    def pack(self, block: RidgeStatistics) -> dict:
        F = block.gram.shape[-1]
        i, j = torch.triu_indices(F, F, device=block.gram.device)
        return {
            "gram_upper": block.gram[..., i, j].to(self.dtype),
            "cross": block.cross,
            "target_power": block.target_power,
            "count": block.count,
            "bias": block.bias,
        }

    def unpack(self, stored: dict) -> RidgeStatistics:
        return RidgeStatistics(
            self._square(stored["gram_upper"], stored["cross"].dtype),
            stored["cross"],
            stored["target_power"],
            stored["count"],
            stored["bias"],
        )

    def add_into(self, total: RidgeStatistics, stored: dict, alpha: float = 1.0) -> None:
        """total += alpha · stored, the Gram unpacked a slice of instances at a time."""
        upper = stored["gram_upper"]
        for chunk in _instance_chunks(total.gram):
            total.gram[chunk].add_(self._square(upper[chunk], total.gram.dtype), alpha=alpha)
        total.cross.add_(stored["cross"], alpha=alpha)
        total.target_power.add_(stored["target_power"], alpha=alpha)
        total.count.add_(stored["count"], alpha=alpha)

    @staticmethod
    def _square(upper: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
        F = round((math.isqrt(8 * upper.shape[-1] + 1) - 1) / 2)
        i, j = torch.triu_indices(F, F, device=upper.device)
        gram = upper.new_zeros(*upper.shape[:-1], F, F, dtype=dtype)
        gram[..., i, j] = upper.to(dtype)
        gram[..., j, i] = upper.to(dtype)
        return gram


def _tensor_fields(stats):
    return [
        (f.name, getattr(stats, f.name))
        for f in dataclasses.fields(stats)
        if isinstance(getattr(stats, f.name), torch.Tensor)
    ]


def _copy(stats):
    """A copy of a statistics dataclass whose tensors may be updated in place."""
    return dataclasses.replace(stats, **{n: t.clone() for n, t in _tensor_fields(stats)})


def _add_into(total, block, alpha: float = 1.0) -> None:
    for name, tensor in _tensor_fields(total):
        tensor.add_(getattr(block, name), alpha=alpha)


def _zero(total) -> None:
    for _, tensor in _tensor_fields(total):
        tensor.zero_()
