"""How a window keeps its blocks of statistics: as they are (:class:`ExactBlocks`), or with
the Gram matrix packed as its float32 upper triangle (:class:`PackedGram`); and the field
operations on blocks that the windows and the stores share."""

from __future__ import annotations

import dataclasses
import functools
import math

import torch

from . import checks
from .linalg import instance_chunks, mirror_upper
from .statistics import RidgeStatistics


class ExactBlocks:
    """Blocks kept as they are (as a dict of their fields)."""

    def __init__(self, kind: type) -> None:
        self.kind = kind

    def pack(self, block) -> dict:
        return {f.name: getattr(block, f.name) for f in dataclasses.fields(block)}

    def unpack(self, stored: dict):
        return self.kind(**stored)

    def add_into(self, total, stored: dict, alpha: float = 1.0) -> None:
        add_block_into(total, self.unpack(stored), alpha)


class PackedGram:
    """Keeps :class:`RidgeStatistics` blocks with the Gram matrix as its upper triangle in
    ``dtype`` (float32: a quarter of a float64 square), the rest as is. For F' features a
    block then takes F'(F' + 1)/2 · 4 bytes per instance instead of F'² · 8: 1.3 MB instead
    of 5.2 MB for F' = 809.

    The triangle is stored row after row (``torch.triu_indices`` order) and moved a row at
    a time: F' contiguous slices cost a few milliseconds where a gather or scatter with
    index tensors over F'(F' + 1)/2 entries per instance costs a few hundred (809 features,
    38 instances), and the leaving block is subtracted from the total row by row, without a
    float64 square of it, the total's lower triangle then mirrored from its upper one.

    A block is kept as the symmetric matrix of its upper triangle: a window of symmetric
    blocks (as :meth:`RidgeStatistics.from_data` computes them, exactly) has the float64
    sums of their rounded squares as its total; a block that is not symmetric has its lower
    triangle replaced by the upper one's mirror once it is subtracted or re-summed (the
    solves read the upper triangle only)."""

    def __init__(self, dtype: torch.dtype = torch.float32) -> None:
        self.dtype = dtype

    def pack(self, block: RidgeStatistics) -> dict:
        """The block as stored (in new memory; a window stores its blocks with
        :meth:`pack_part`, in memory from :meth:`reserve`)."""
        (stored,) = self.reserve(block, 1)
        return self.pack_part(block, slice(None), stored)

    def reserve(self, block: RidgeStatistics, count: int, instances: int | None = None):
        """Memory for ``count`` stored blocks like ``block`` (of ``instances`` instances if
        given, else of ``block``'s), for :meth:`pack_part` to fill: the whole window's, taken at
        once."""
        E = block.gram.shape[0] if instances is None else instances
        shape = (E, *self._packed_shape(block.gram)[1:])
        return [
            {
                "gram_upper": block.gram.new_empty(shape, dtype=self.dtype),
                "cross": block.cross.new_empty(E, *block.cross.shape[1:]),
                "target_power": block.target_power.new_empty(E, *block.target_power.shape[1:]),
                "count": block.count.new_empty(E),
                "bias": block.bias,
            }
            for _ in range(count)
        ]

    def pack_part(self, block: RidgeStatistics, part: slice, into: dict) -> dict:
        """Store ``block``, the statistics of instances ``part``, into the stored block
        ``into`` (from :meth:`reserve`, or one that left the window); returns ``into``."""
        upper = into["gram_upper"][part]
        for row, segment in triangle_rows(block.gram.shape[-1]):
            upper[..., segment] = block.gram[..., row, row:]
        for name in ("cross", "target_power", "count"):
            into[name][part] = getattr(block, name)
        return into

    @staticmethod
    def _packed_shape(gram: torch.Tensor) -> tuple[int, ...]:
        F = gram.shape[-1]
        return (*gram.shape[:-2], F * (F + 1) // 2)

    def unpack(self, stored: dict) -> RidgeStatistics:
        return RidgeStatistics(
            self._square(stored["gram_upper"], stored["cross"].dtype),
            stored["cross"],
            stored["target_power"],
            stored["count"],
            stored["bias"],
        )

    def add_into(self, total: RidgeStatistics, stored: dict, alpha: float = 1.0) -> None:
        """total += alpha · stored, the Gram's two triangles from the packed rows."""
        add_triangle_into(total.gram, stored["gram_upper"], alpha)
        total.cross.add_(stored["cross"], alpha=alpha)
        total.target_power.add_(stored["target_power"], alpha=alpha)
        total.count.add_(stored["count"], alpha=alpha)

    def resum(self, total: RidgeStatistics, window) -> None:
        """total = the sum of the stored blocks, in their order. The triangles are summed
        packed, in ``total``'s dtype, and unpacked once: the same additions, in the same
        order, as adding each block's square to a zeroed total."""
        zero_block(total)
        for chunk in instance_chunks(total.gram):
            uppers = [stored["gram_upper"][chunk] for stored in window]
            summed = uppers[0].new_zeros(uppers[0].shape, dtype=total.gram.dtype)
            for upper in uppers:
                summed.add_(upper)
            add_triangle_into(total.gram[chunk], summed)
        for stored in window:
            total.cross.add_(stored["cross"])
            total.target_power.add_(stored["target_power"])
            total.count.add_(stored["count"])

    @staticmethod
    def _square(upper: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
        F = round((math.isqrt(8 * upper.shape[-1] + 1) - 1) / 2)
        gram = upper.new_zeros(*upper.shape[:-1], F, F, dtype=dtype)
        add_triangle_into(gram, upper)
        return gram


@functools.lru_cache(maxsize=16)
def triangle_rows(F: int) -> tuple[tuple[int, slice], ...]:
    """For each row r of an F × F upper triangle stored row after row, (r, the slice of the
    packed vector holding its entries r … F − 1)."""
    rows, start = [], 0
    for row in range(F):
        rows.append((row, slice(start, start + F - row)))
        start += F - row
    return tuple(rows)


def add_triangle_into(square: torch.Tensor, upper: torch.Tensor, alpha: float = 1.0) -> None:
    """square += alpha · (the symmetric matrix whose upper triangle is ``upper``), in place:
    (…, F, F) and (…, F(F + 1)/2). The upper triangle is added row by row and mirrored into
    the lower one, so ``square`` leaves symmetric; for a square that was symmetric, these
    are the sums of adding to both triangles, without adding down columns (a cache line
    per entry)."""
    for row, segment in triangle_rows(square.shape[-1]):
        square[..., row, row:].add_(upper[..., segment], alpha=alpha)
    mirror_upper(square)


def consecutive_parts(parts, instances: int):
    """The ``(slice, block)`` pairs of ``parts``, checked to cover instances 0 … E − 1 in
    order, each block of its slice's size (reserved memory is uninitialised: a gap would
    be a silent wrong total)."""
    instances = checks.positive_int("instances", instances)
    expected = 0
    for part, block in parts:
        start, stop, step = part.indices(instances)
        if start != expected or step != 1 or stop <= start or block.count.shape[0] != stop - start:
            raise ValueError(
                f"parts must be consecutive slices of instances 0 … {instances - 1} with blocks "
                f"of their size: got slice({part.start}, {part.stop}) with "
                f"{block.count.shape[0]} instances after instance {expected - 1}"
            )
        expected = stop
        yield part, block
    if expected != instances:
        raise ValueError(f"parts cover instances 0 … {expected - 1}, not 0 … {instances - 1}")


def instance_slice(stats: RidgeStatistics, part: slice) -> RidgeStatistics:
    """A view of instances ``part`` of ``stats``."""
    return dataclasses.replace(stats, **stored_instance_slice(dict(tensor_fields(stats)), part))


def stored_instance_slice(stored: dict, part: slice) -> dict:
    """Views of instances ``part`` of every tensor in ``stored``."""
    return {k: v[part] if isinstance(v, torch.Tensor) else v for k, v in stored.items()}


def empty_block_like(block: RidgeStatistics, instances: int) -> RidgeStatistics:
    return dataclasses.replace(
        block, **{n: t.new_empty(instances, *t.shape[1:]) for n, t in tensor_fields(block)}
    )


def copy_block_into(total, block) -> None:
    for name, tensor in tensor_fields(total):
        tensor.copy_(getattr(block, name))


def assemble_parts(parts: list, instances: int) -> RidgeStatistics:
    total = empty_block_like(parts[0][1], instances)
    for part, block in parts:
        copy_block_into(instance_slice(total, part), block)
    return total


def clone_fields(fields: dict) -> dict:
    return {k: v.clone() if isinstance(v, torch.Tensor) else v for k, v in fields.items()}


def tensor_fields(stats):
    return [
        (f.name, getattr(stats, f.name))
        for f in dataclasses.fields(stats)
        if isinstance(getattr(stats, f.name), torch.Tensor)
    ]


def copy_block(stats):
    """A copy of a statistics dataclass whose tensors may be updated in place."""
    return dataclasses.replace(stats, **{n: t.clone() for n, t in tensor_fields(stats)})


def add_block_into(total, block, alpha: float = 1.0) -> None:
    for name, tensor in tensor_fields(total):
        tensor.add_(getattr(block, name), alpha=alpha)


def zero_block(total) -> None:
    for _, tensor in tensor_fields(total):
        tensor.zero_()
