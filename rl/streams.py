"""Per-element random streams for batched simulations, without a Python loop over elements.

Element b of a batch with seed s draws from its own stream, keyed by ``s + b``: the n-th
draw of element b is ``splitmix64(key_b · φ + n)`` (Steele et al. 2014), a counter-based
generator. So element b of a batched run equals a single-element run seeded ``s + b``,
whatever the other elements do, on every device.
"""

from __future__ import annotations

import torch

from torch_esn import checks

_GOLDEN = -7046029254386353131  # 0x9E3779B97F4A7C15 as a signed int64
_MIX1 = -4658895280553007687  # 0xBF58476D1CE4E5B9
_MIX2 = -7723592293110705685  # 0x94D049BB133111EB


def _shift_right(z: torch.Tensor, bits: int) -> torch.Tensor:
    """Logical right shift of int64 (torch's >> is arithmetic on negative values)."""
    return (z >> bits) & ((1 << (64 - bits)) - 1)


def splitmix64(x: torch.Tensor) -> torch.Tensor:
    """The splitmix64 finaliser on int64 tensors (two's-complement wrap-around)."""
    z = x + _GOLDEN
    z = (z ^ _shift_right(z, 30)) * _MIX1
    z = (z ^ _shift_right(z, 27)) * _MIX2
    return z ^ _shift_right(z, 31)


_CACHE_SIZE = 64


def _to_unit(bits: torch.Tensor) -> torch.Tensor:
    """U[0, 1) float64 from the top 53 of 64 bits."""
    return _shift_right(bits, 11).to(torch.float64) * 2.0**-53


class StreamRNG:
    """B independent counter-based streams of uniform numbers.

    Args:
        num_streams: B.
        seed: stream b is keyed by ``seed + b``, or by ``seed[b]`` for a sequence of B
            seeds; ``None`` draws a seed from torch's global generator (so
            ``torch.manual_seed`` makes it reproducible).
        device: where the counters and draws live.
    """

    def __init__(self, num_streams: int, seed=None, device=None) -> None:
        if seed is None:
            seed = int(torch.randint(0, 2**62, ()))
        seeds = torch.as_tensor(
            checks.seeds("seed", seed, num_streams), dtype=torch.int64, device=device
        )
        self.stream_seeds = seeds
        self.seed = int(seeds[0])
        self.keys = seeds * _GOLDEN
        self.counters = torch.zeros(num_streams, dtype=torch.int64, device=device)
        self._cache: torch.Tensor | None = None  # uniforms for counters base … base + K − 1
        self._cache_base = self.counters

    def bits(self, mask: torch.Tensor | None = None, n: int | None = None) -> torch.Tensor:
        """64-bit draws: (B,) int64, or (B, n) for ``n`` draws at once (one tensor program,
        the same numbers as n successive calls); only masked streams advance."""
        count = 1 if n is None else n
        offsets = torch.arange(count, device=self.keys.device)
        out = splitmix64((self.keys + self.counters)[:, None] + offsets)
        if mask is None:
            self.counters += count
        else:
            self.counters += mask.to(torch.int64) * count
        return out[:, 0] if n is None else out

    def uniform(
        self, mask: torch.Tensor | None = None, dtype=torch.float64, n: int | None = None
    ) -> torch.Tensor:
        """U[0, 1) per stream, (B,) or (B, n), from the top 53 bits."""
        if n is None:
            return self._next_uniform(mask).to(dtype)
        return _to_unit(self.bits(mask, n)).to(dtype)

    def _next_uniform(self, mask: torch.Tensor | None) -> torch.Tensor:
        """One draw per stream, read from a cache of each stream's next draws (the same
        numbers, computed ``_CACHE_SIZE`` at a time: masked draws, e.g. episode starts,
        come one step at a time and would otherwise cost a whole hash per step)."""
        offset = self.counters - self._cache_base
        if self._cache is None or bool((offset >= _CACHE_SIZE).any()):
            self._cache_base = self.counters.clone()
            self._cache = _to_unit(self.bits(n=_CACHE_SIZE))
            self.counters.copy_(self._cache_base)  # bits advanced them; the reads below do
            offset = torch.zeros_like(offset)
        out = self._cache.gather(1, offset.unsqueeze(1))[:, 0]
        self.counters += 1 if mask is None else mask.to(torch.int64)
        return out

    def integers(self, high: int, mask: torch.Tensor | None = None) -> torch.Tensor:
        """Uniform integers in [0, high) per stream (B,) int64."""
        return (self.uniform(mask) * high).to(torch.int64).clamp_(max=high - 1)

    def state_dict(self) -> dict:
        return {"stream_seeds": self.stream_seeds.clone(), "counters": self.counters.clone()}

    def load_state_dict(self, state: dict) -> None:
        seeds = state["stream_seeds"].to(self.counters.device)
        if seeds.shape != self.counters.shape:
            raise ValueError(
                f"the state holds {seeds.numel()} streams, this generator {self.counters.numel()}"
            )
        self.stream_seeds, self.seed = seeds.clone(), int(seeds[0])
        self.keys = self.stream_seeds * _GOLDEN
        self.counters.copy_(state["counters"])
        self._cache = None
