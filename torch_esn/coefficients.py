"""The coefficients a :class:`~torch_esn.Reservoir` takes per instance and can learn — the
spectral radius α, the input scale σ_in and the leak rate λ — and how a setting of them
replaces others among its keyword arguments."""

from __future__ import annotations

from collections.abc import Mapping

# the coefficients a reservoir takes per instance and can learn: α, σ_in and λ
COEFFICIENTS = ("spectral_radius", "input_scale", "leak_rate")
LEARNABLE = COEFFICIENTS


def coefficient_changes(setting: Mapping[str, object]) -> dict:
    """The :class:`Reservoir` keyword arguments that apply ``setting`` (names among
    :data:`COEFFICIENTS`, values scalar or per instance) over a set of others: a leak rate
    replaces the thesis's λ = Δt / C, so ``time_constant`` and ``dt`` become None."""
    unknown = [name for name in setting if name not in COEFFICIENTS]
    if unknown:
        raise ValueError(f"setting may change {', '.join(COEFFICIENTS)}, got {unknown[0]!r}")
    changes = dict(setting)
    if "leak_rate" in changes:
        changes.update(time_constant=None, dt=None)
    return changes
