"""Datasets of rolled-out episodes: LeRobot v3.0 on disk plus the sandbox's extras.

``record`` (one episode in memory), ``writer`` (shards and the final v3.0 layout),
``reader`` (episodes back), ``loader`` (fixed-length training clips), ``generator`` (oracle
rollouts, resumable and parallel), ``inspect`` (info and contact sheets).
"""
