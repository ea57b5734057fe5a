"""The SlotDiT agents' results do not depend on ``--workers``: every episode's agent computes
with the same torch thread count (``--agent-threads``) in the one-process path and in the
spawned workers, so the shipped checkpoints give identical per-episode results."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TASKS = "lt-block4-b2b,lt-block4-b2R"


def _eval(out: Path, agent: str, workers: int, *extra: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run(
        [sys.executable, "-m", "sandbox", "eval", "--task", TASKS, "--agent", agent,
         "--episodes", "2", "--seed", "0", "--workers", str(workers), "--no-video",
         "--no-progress", "--out", str(out), *extra],
        cwd=out.parent, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    return json.loads((out / "results.json").read_text())


@pytest.mark.parametrize("agent, extra", [
    ("oracle", ("--max-steps", "40")),
    ("slotdit-state", ("--agent-option", "sampling_steps=2", "--max-steps", "20")),
    ("slotdit", ("--agent-option", "sampling_steps=2", "--max-steps", "20")),
])
def test_workers_do_not_change_the_slotdit_agents_results(agent, extra, tmp_path):
    one = _eval(tmp_path / "one", agent, 1, *extra)
    two = _eval(tmp_path / "two", agent, 2, *extra)
    assert two["metadata"]["workers"] == 2
    assert [(e["task"], e["episode"]) for e in one["per_episode"]] == [
        (t, ep) for t in TASKS.split(",") for ep in (0, 1)]
    assert one["per_episode"] == two["per_episode"]
