"""Agents with the interfaces RL libraries use (the ``gym`` extra)."""

from .esn_agent import EPSILON_SWITCHES, EPSILON_VALUES, ESNAgent

__all__ = ["EPSILON_SWITCHES", "EPSILON_VALUES", "ESNAgent"]
