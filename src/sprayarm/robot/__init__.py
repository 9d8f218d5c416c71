"""The machine as a description: joints, limits, weights, frames, and its kinematics."""

from sprayarm.robot.description import LinearConstraint, NozzleCircling, Redundancy
from sprayarm.robot.model import Robot, load_robot

__all__ = ["LinearConstraint", "NozzleCircling", "Redundancy", "Robot", "load_robot"]
