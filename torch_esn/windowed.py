"""Statistics over a window of row blocks: sliding (with compact storage for the blocks)
or exponentially forgetting.

A readout refitted every few steps on the last W rows (the finite-horizon trainer of ch. 4,
Algorithm 3) needs the statistics of those rows only: the window adds the newest block and
subtracts the one that leaves, so a refit costs a solve, not a pass over W rows. An
exponential window weighs the rows by age instead and keeps no blocks at all.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections import deque

import torch

from . import checks
from .statistics import RidgeStatistics
from .stores import (
    ExactBlocks,
    add_block_into,
    assemble_parts,
    clone_fields,
    consecutive_parts,
    copy_block,
    copy_block_into,
    empty_block_like,
    instance_slice,
    stored_instance_slice,
    tensor_fields,
    zero_block,
)


class _RunningTotal:
    """What both windows keep: the running total of their blocks' statistics, of ``kind``,
    and the number of pushes since the last clear."""

    kind: type
    _total = None
    _pushes = 0

    @property
    def total(self):
        if self._total is None:
            raise ValueError("no block has been pushed yet")
        return self._total

    def _check_shapes(self, block) -> None:
        """A block joins only statistics of its own problem (as many features and outputs
        per instance): another shape would broadcast or fail deep inside the sum."""
        if self._total is None:
            return
        for name, tensor in tensor_fields(self._total):
            other = getattr(block, name)
            if other.shape[1:] != tensor.shape[1:]:
                raise ValueError(
                    f"a block whose {name} is {tuple(other.shape[1:])} per instance cannot "
                    f"join statistics whose {name} is {tuple(tensor.shape[1:])} (another "
                    "problem: other features or outputs)"
                )

    def _take_parts(self, first, parts, instances: int, update, after=None) -> None:
        """Take a block given as consecutive ``(slice, block)`` parts (``first``, then the
        rest of ``parts``) into the total a slice at a time: copied into a new total, else
        ``update(total slice, block)``; then ``after(part, block, total slice)`` if given.
        Parts that do not cover the instances leave a partial total: it is forgotten."""
        fresh = self._total is None
        if fresh:
            self._total = empty_block_like(first[1], instances)
        try:
            for part, block in itertools.chain([first], parts):
                total = instance_slice(self._total, part)
                if fresh:
                    copy_block_into(total, block)
                else:
                    update(total, block)
                if after is not None:
                    after(part, block, total)
        except ValueError:
            self.clear()
            raise

    def _load_total(self, state: dict) -> None:
        total = state["total"]
        self._total = None if total is None else self.kind(**clone_fields(total))
        self._pushes = int(state["pushes"])


class WindowedStatistics(_RunningTotal):
    """Statistics of the last ``blocks`` pushed row blocks (a sliding window).

    ``push`` adds the newest block's statistics and subtracts the one that leaves the
    window, so a refit over a window of W rows costs O(F³) for the solve, not O(W·F²).
    To keep rounding from accumulating, the total is re-summed from the stored blocks
    once per ``blocks`` pushes. Any additive statistics work (a dataclass of tensors with
    ``+`` and ``−``); ``kind`` names the class, for :meth:`load_state_dict`.

    ``store`` decides how the blocks waiting to leave are kept: as they are (default), or
    compressed, e.g. :class:`PackedGram` — the Gram's upper triangle in float32, a quarter
    of the memory — while the running total stays exact in float64 (only the subtraction of
    a leaving block, and the periodic re-sum, see the stored copies). A store has
    ``pack(block)``, ``unpack(stored)`` and ``add_into(total, stored, alpha)``; optionally
    ``resum(total, stored_blocks)`` (a faster re-sum than block by block), and
    ``reserve(block, count, instances)`` with ``pack_part(block, part, into)`` (filling ``into``):
    then the window takes memory for all its blocks at the first push, stores each block
    in a leaving one's memory, and accepts blocks a slice of instances at a time
    (:meth:`push_parts`).
    """

    def __init__(self, blocks: int, kind: type = RidgeStatistics, store=None) -> None:
        self.blocks = checks.positive_int("blocks", blocks)
        self.kind = kind
        self.store = store if store is not None else ExactBlocks(kind)
        self._window: deque[dict] = deque()
        self._spare: list[dict] = []  # reserved memory not yet holding a block
        self._total = None
        self._pushes = 0

    def push(self, block) -> None:
        """Add the newest block; the oldest leaves once the window holds ``blocks``."""
        self._check_instances(block.count.shape[0])
        self._check_shapes(block)
        if getattr(self.store, "pack_part", None) is not None:
            self.push_parts([(slice(0, block.count.shape[0]), block)], block.count.shape[0])
            return
        # The total is updated in place, so the window needs no full-size temporaries
        # beyond the new block itself (150 Acrobot trials hold 0.8 GB per float64 Gram).
        leaving = self._window.popleft() if len(self._window) == self.blocks else None
        if self._total is None:
            self._total = copy_block(block)
        else:
            add_block_into(self._total, block)
        if leaving is not None:
            self.store.add_into(self._total, leaving, alpha=-1.0)
        self._window.append(self.store.pack(block))
        self._after_push()

    def _check_instances(self, instances: int) -> None:
        """A block joins the window only with as many instances as its statistics have (a
        block of one instance would otherwise broadcast into every one of them)."""
        if self._total is not None and self._total.count.shape[0] != instances:
            raise ValueError(
                f"a block of {instances} instances cannot join a window of "
                f"{self._total.count.shape[0]}"
            )

    def _after_push(self) -> None:
        self._pushes += 1
        if self._pushes % self.blocks == 0:
            resum = getattr(self.store, "resum", None)
            if resum is not None:  # a store may sum its blocks faster than one by one
                resum(self._total, self._window)
            else:
                zero_block(self._total)
                for stored in self._window:
                    self.store.add_into(self._total, stored)

    def push_parts(self, parts, instances: int) -> None:
        """:meth:`push` of a block of ``instances`` instances given as consecutive slices:
        ``parts`` yields ``(slice, block of those instances)`` (e.g.
        :meth:`RidgeStatistics.parts_from_data`), so that no whole float64 block need exist
        at once. Every value is bit for bit what :meth:`push` of the assembled block gives.
        Needs a store that packs slices (``pack_part``, as :class:`PackedGram` does); with
        another store the parts are assembled and pushed."""
        self._check_instances(instances)
        pack_part = getattr(self.store, "pack_part", None)
        if pack_part is None:
            self.push(assemble_parts(list(consecutive_parts(parts, instances)), instances))
            return
        parts = consecutive_parts(parts, instances)
        first = next(parts)
        self._check_shapes(first[1])
        # Every block lives in memory reserved at the first push (a leaving block's memory
        # stores the next): nothing a push stores is allocated between a refit's
        # temporaries, where it would fragment the heap.
        if not self._window and not self._spare:
            self._spare = self.store.reserve(first[1], self.blocks, instances)
        leaving = self._window.popleft() if len(self._window) == self.blocks else None
        stored = leaving if leaving is not None or not self._spare else self._spare.pop()
        if stored is None:  # past the memory reserved before a clear()
            stored = self.store.reserve(first[1], 1, instances)[0]

        def leave_and_store(part, block, total):
            if leaving is not None:  # its slice is consumed before the new block takes it
                self.store.add_into(total, stored_instance_slice(leaving, part), alpha=-1.0)
            pack_part(block, part, stored)  # fills ``stored`` in place

        self._take_parts(first, parts, instances, add_block_into, leave_and_store)
        self._window.append(stored)
        self._after_push()

    def __len__(self) -> int:
        return len(self._window)

    def clear(self) -> None:
        """Forget every block (a readout whose rows are re-partitioned starts afresh); their
        memory stores the next blocks."""
        if getattr(self.store, "pack_part", None) is not None:
            self._spare.extend(self._window)
        self._window.clear()
        self._total = None
        self._pushes = 0

    def nbytes(self) -> int:
        """Memory held by the stored blocks and the total, in bytes."""

        def size(values):
            return sum(t.element_size() * t.numel() for t in values if isinstance(t, torch.Tensor))

        total = 0 if self._total is None else size(dataclasses.asdict(self._total).values())
        stored = [*self._window, *self._spare]
        return total + sum(size(block.values()) for block in stored)

    def state_dict(self) -> dict:
        """The window's blocks and running total, as tensors (``torch.load(weights_only=
        True)`` reads it back). Like :meth:`torch.nn.Module.state_dict`, the tensors are the
        window's own: later pushes overwrite them (a leaving block's memory stores the next
        one), so save or clone the state before pushing more."""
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
        # copies: this window recycles its blocks' memory and must not share it
        self._window = deque(clone_fields(stored) for stored in state["window"])
        self._spare = []
        self._load_total(state)


class DecayingStatistics(_RunningTotal):
    r"""Statistics of every pushed block, the older weighted less: an exponential window.

    Each push multiplies the total by ``decay`` (λ) before adding the newest block, so
    after pushes of blocks :math:`S_1 \dots S_n`

    .. math:: S = \sum_{k=1}^{n} \lambda^{\,n-k} S_k ,

    the statistics of every row seen, a row of age k blocks weighted λ^k (its weight in a
    least-squares fit: the fit of weighted rows). With blocks of m rows the weights sum to
    at most m / (1 − λ) rows: ``decay = 1 − m / W`` gives the same total weight as a sliding
    window of W rows (:class:`WindowedStatistics`), with a smooth edge and without its
    memory — only the total is kept (for the Acrobot critic's 809 features, 5.2 MB per
    instance against a sliding 40k window's 53 MB of packed blocks). Rounding errors decay
    with the rows: no re-sum is needed.

    The interface is :class:`WindowedStatistics`'s (``push``, ``push_parts``, ``total``,
    ``clear``, ``state_dict``), so a trainer takes either. Any statistics dataclass whose
    tensors scale linearly works (``kind`` names it, for :meth:`load_state_dict`).
    """

    def __init__(self, decay: float, kind: type = RidgeStatistics) -> None:
        decay = checks.finite_number("decay", decay, minimum=0.0)
        if not 0.0 < decay < 1.0:
            raise ValueError(f"decay must be in (0, 1), got {decay!r}")
        self.decay, self.kind = float(decay), kind
        self._total = None
        self._pushes = 0

    def push(self, block) -> None:
        """total ← λ · total + block."""
        self.push_parts([(slice(0, block.count.shape[0]), block)], block.count.shape[0])

    def push_parts(self, parts, instances: int) -> None:
        """:meth:`push` of a block of ``instances`` instances given as consecutive slices
        ``(slice, block of those instances)``: each slice of the total is updated from its
        part, so no whole block need exist at once; the result is :meth:`push`'s bit for bit."""
        parts = consecutive_parts(parts, instances)
        first = next(parts)
        if self._total is not None and self._total.count.shape[0] != instances:
            raise ValueError(
                f"a block of {instances} instances cannot join statistics of "
                f"{self._total.count.shape[0]}"
            )
        self._check_shapes(first[1])

        def decay_and_add(total, block):
            for name, tensor in tensor_fields(total):
                tensor.mul_(self.decay).add_(getattr(block, name))

        self._take_parts(first, parts, instances, decay_and_add)
        self._pushes += 1

    def __len__(self) -> int:
        """The number of blocks pushed since the last :meth:`clear`."""
        return self._pushes

    def clear(self) -> None:
        """Forget every block."""
        self._total = None
        self._pushes = 0

    def nbytes(self) -> int:
        """Memory held by the total, in bytes."""
        if self._total is None:
            return 0
        return sum(t.element_size() * t.numel() for _, t in tensor_fields(self._total))

    def state_dict(self) -> dict:
        """The decay, the pushes and the running total, as tensors (``torch.load(
        weights_only=True)`` reads it back); the tensors are the window's own, updated in
        place by later pushes."""
        total = None if self._total is None else dataclasses.asdict(self._total)
        return {"decay": self.decay, "pushes": self._pushes, "total": total}

    def load_state_dict(self, state: dict) -> None:
        if float(state["decay"]) != self.decay:
            raise ValueError(f"the state was saved with decay {state['decay']}, not {self.decay}")
        self._load_total(state)
