"""The landscape experiment's neighbourhoods: inside the search box, within the radius."""

import math

import pytest
import torch

from experiments.tune_landscape import neighbours, summary
from experiments.tune_timeseries import BOUNDS

SETTING = dict(spectral_radius=0.9, leak_rate=0.5, input_scale=0.5, input_bias=1.99, ridge=1e-8)


def scaled(name, value):
    return math.log(value) if name in ("input_scale", "ridge") else value


def test_neighbours_lie_within_the_radius_and_the_box():
    radius = 0.05
    settings = neighbours(SETTING, points=200, radius=radius, seed=0)
    assert len(settings) == 201
    assert settings[0] == pytest.approx(SETTING)
    for name, (low, high) in BOUNDS.items():
        width = scaled(name, high) - scaled(name, low)
        values = torch.tensor([s[name] for s in settings[1:]], dtype=torch.float64)
        assert bool((values >= low * (1 - 1e-12)).all() and (values <= high * (1 + 1e-12)).all())
        offsets = torch.tensor([scaled(name, v) - scaled(name, SETTING[name]) for v in values])
        assert float(offsets.abs().max()) <= radius * width * (1 + 1e-9)
        assert float(offsets.abs().max()) > 0.5 * radius * width  # they do spread
    # input_bias starts 0.01 below its box's top: the draws above it are clipped to 2.0
    assert max(s["input_bias"] for s in settings) == pytest.approx(BOUNDS["input_bias"][1])


def test_neighbours_are_seeded_and_radius_zero_repeats_the_setting():
    assert neighbours(SETTING, 5, 0.01, seed=3) == neighbours(SETTING, 5, 0.01, seed=3)
    assert neighbours(SETTING, 5, 0.01, seed=3) != neighbours(SETTING, 5, 0.01, seed=4)
    for s in neighbours(SETTING, 4, 0.0, seed=0):
        assert s == pytest.approx(SETTING)
    with pytest.raises(ValueError, match="radius"):
        neighbours(SETTING, 4, -0.1, seed=0)
    with pytest.raises(ValueError, match="points"):
        neighbours(SETTING, 0, 0.01, seed=0)


def test_summary_counts_neighbours_at_or_below_the_threshold():
    row = summary(torch.tensor([-3.0, -2.0, -3.5, -3.0, -1.0], dtype=torch.float64), -3.0)
    assert row == dict(at=-3.0, median=-2.5, best=-3.5, worst=-1.0, at_or_below_tpe=0.5)
