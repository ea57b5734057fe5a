"""Agents: learned models, baselines, training and planners. They speak end-effector targets."""
