"""Recurrent weights in compressed sparse rows, and the rules that say when sparse products
are cheaper than dense ones on a CPU.

Two kernels read the weights. The per-element ones (one state per instance and step: the RL
critics' steps) take a dense row as one vectorised dot product, against a gather per
nonzero for CSR; the block kernels (several states per instance: batches of sequences) run
both forms as a multiply-add over the block's states for each weight, where a CSR nonzero
costs only a few dense entries. So the block kernels prefer CSR at densities where the
per-element ones do not (:func:`prefer_dense`, :func:`prefer_dense_blocks`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import torch

# Measured on an x86-64 core: a vectorised dense row costs ~0.06 ns per entry while the
# matrix stays in L2 (~0.17 ns beyond), a CSR gather ~0.75 ns per nonzero.
_DENSE_NS_IN_CACHE, _DENSE_NS_BEYOND, _CSR_NS = 0.06, 0.17, 0.75


def prefer_dense(instances: int, hidden_size: int, nonzeros: int, element_size: int) -> bool:
    """The one dense-or-sparse rule: whether E dense (N, N) products are cheaper than a CSR
    product over ``nonzeros`` entries, by the cost model above."""
    per_entry = (
        _DENSE_NS_IN_CACHE
        if hidden_size * hidden_size * element_size <= 1 << 20
        else _DENSE_NS_BEYOND
    )
    return instances * hidden_size * hidden_size * per_entry < _CSR_NS * nonzeros


# Measured on the block kernels (x86-64, one core, N = 100…1000, 16–256 states a block):
# a CSR nonzero costs 1.5–6 dense entries, about 3 at densities 0.1–0.3.
_BLOCK_CSR_IN_DENSE_ENTRIES = 3.0


def prefer_dense_blocks(instances: int, hidden_size: int, nonzeros: int) -> bool:
    """Whether the block kernels should take W dense: when the nonzeros, at the cost above,
    outweigh the E·N² dense entries (above a density of about ⅓)."""
    return _BLOCK_CSR_IN_DENSE_ENTRIES * nonzeros > instances * hidden_size * hidden_size


@dataclass(frozen=True)
class CSR:
    """Recurrent weights in compressed sparse rows, built once from (E, N, N).

    Attributes:
        row_pointers: (E·N + 1,) int64 offsets into ``values``; rows of instance e are
            e·N … e·N + N − 1.
        columns: (nnz,) int32 column within the instance's own (N, N) block.
        values: (nnz,) the nonzero weights, row-major.
        block_diagonal: the same matrix as one (E·N, E·N) torch CSR tensor.
    """

    row_pointers: torch.Tensor
    columns: torch.Tensor
    values: torch.Tensor
    block_diagonal: torch.Tensor
    _per_instance: dict = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def from_dense(cls, weight: torch.Tensor) -> CSR:
        E, N, _ = weight.shape
        e, i, j = weight.nonzero(as_tuple=True)  # row-major order: sorted by (e, i)
        rows = e * N + i
        counts = torch.bincount(rows, minlength=E * N)
        row_pointers = torch.cat([counts.new_zeros(1), counts.cumsum(0)])
        values = weight[e, i, j]
        # int32 indices where they fit: the CPU sparse kernels convert int64 to int32 on
        # every product otherwise.
        index = torch.int32 if E * N < 2**31 and len(rows) < 2**31 else torch.int64
        with warnings.catch_warnings():  # torch flags its sparse CSR support as beta
            warnings.simplefilter("ignore", UserWarning)
            block_diagonal = torch.sparse_csr_tensor(
                row_pointers.to(index),
                (e * N + j).to(index),
                values,
                (E * N, E * N),
                check_invariants=False,
            )
        return cls(row_pointers, j.to(torch.int32), values, block_diagonal)

    def instance_row_pointers(self, hidden_size: int) -> torch.Tensor:
        """(E, N + 1) int64: row i of instance e spans ``[p[e, i], p[e, i + 1])`` (computed
        once per N)."""
        if hidden_size not in self._per_instance:
            E = (self.row_pointers.numel() - 1) // hidden_size
            pointers = self.row_pointers.as_strided((E, hidden_size + 1), (hidden_size, 1))
            self._per_instance[hidden_size] = pointers.contiguous()
        return self._per_instance[hidden_size]

    def sliced(self, hidden_size: int, slice_rows: int = 8) -> tuple[torch.Tensor, ...]:
        """The rows in sliced ELLPACK form, sorted by length, as the candidate kernel takes
        them (computed once per N). Each instance's rows are ordered longest first and
        taken ``slice_rows`` at a time: slice s holds ``width[e, s]`` slots per row (its
        longest row's entries), slot q of its r-th row at ``base[e, s] + q · slice_rows +
        r`` of ``columns`` and ``values``; position p of the order is row ``rows[e, p]``
        (N for the padding after the last row) with ``lengths[e, p]`` entries of its own,
        the rest zeros. Sorting keeps the slices' padding small.

        Returns:
            ``(lengths, base, width, rows, columns, values)``: (E, S·slice_rows) int32,
            (E, S) int64, (E, S) int32, (E, S·slice_rows) int32, (total,) int32 and
            (total,) in the weights' dtype, S = ⌈N / slice_rows⌉.
        """
        key = ("sliced", hidden_size, slice_rows)
        if key not in self._per_instance:
            pointers = self.instance_row_pointers(hidden_size)  # (E, N + 1)
            E, N = pointers.shape[0], hidden_size
            S = -(-N // slice_rows)
            counts = pointers.new_zeros(E, S * slice_rows)  # the padding rows have none
            counts[:, :N] = pointers.diff(dim=1)
            lengths, rows = counts.sort(dim=1, descending=True, stable=True)
            position = torch.empty_like(rows)  # each row's place in the order
            position.scatter_(
                1, rows, torch.arange(S * slice_rows, device=rows.device).expand(E, -1)
            )
            width = lengths.view(E, S, slice_rows).amax(-1)  # (E, S)
            sizes = (width * slice_rows).flatten()
            base = torch.cat([sizes.new_zeros(1), sizes.cumsum(0)[:-1]]).view(E, S)
            # each nonzero's row (e, i), its slot q within the row, and its place
            flat_row = torch.repeat_interleave(
                torch.arange(E * N, device=counts.device), counts[:, :N].flatten()
            )
            e, i = flat_row // N, flat_row % N
            q = torch.arange(len(flat_row), device=counts.device) - self.row_pointers[flat_row]
            p = position[e, i]
            place = base[e, p // slice_rows] + q * slice_rows + p % slice_rows
            total = int(sizes.sum())
            columns = self.columns.new_zeros(total)
            values = self.values.new_zeros(total)
            columns[place], values[place] = self.columns, self.values
            self._per_instance[key] = (
                lengths.to(torch.int32),
                base,
                width.to(torch.int32),
                rows.clamp(max=N).to(torch.int32),
                columns,
                values,
            )
        return self._per_instance[key]
