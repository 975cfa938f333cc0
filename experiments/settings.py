"""Reservoir coefficients from the command line: ``--set spectral_radius=0.6,leak_rate=0.5``.

The coefficients a screen changes are those :class:`torch_esn.Reservoir` takes per instance:
the spectral radius α, the input scale σ_in and the leak rate λ.
"""

from __future__ import annotations

from torch_esn.reservoir import COEFFICIENTS


def parse_setting(text: str) -> dict[str, float]:
    """``"name=value,name=value"`` over :data:`COEFFICIENTS`."""
    setting = {}
    for item in text.split(","):
        name, _, value = item.partition("=")
        name = name.strip()
        if name not in COEFFICIENTS:
            raise ValueError(f"--set: {name!r} is not one of {COEFFICIENTS} (in {text!r})")
        try:
            setting[name] = float(value)
        except ValueError:
            raise ValueError(f"--set: {name}={value!r} is not a number (in {text!r})") from None
    return setting


def describe(setting: dict[str, float]) -> str:
    """``"spectral_radius 0.6, leak_rate 0.5"``."""
    return ", ".join(f"{name} {value:.4g}" for name, value in setting.items())
