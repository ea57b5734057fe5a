"""Robot arms, one module per arm, each with its tool."""

from sandbox.robots.robot import RobotDescription

__all__ = ["RobotDescription"]
