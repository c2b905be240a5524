"""Simulation: the velocity-controlled robot of eq 1."""

from .simulated_robot import SimulatedRobot

__all__ = ["SimulatedRobot"]
