"""Adding a task for the SlotDiT agents touches only the task's own files and its checkpoints.

The task here is a plugin package written into a temporary folder: its own ``Task`` subclass
(LanguageTable's pushing rules under a new name), a ``TaskSpec`` of a new environment family
with its own planning loop (``agent_defaults``), and an entry point in ``sandbox.tasks``. Its
checkpoints are trained on its own generated episodes and indexed under its family in a
checkpoint folder of its own (``SANDBOX_CHECKPOINTS``). Nothing in ``sandbox``, ``tasks`` or
``agents`` is edited, and ``slotdit-state`` runs on it with the task's planning loop.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

PLUGIN = '''
from functools import partial

from sandbox.env import TabletopEnv
from sandbox.registry import TaskSpec
from tasks.language_table.oracle import PushOracle
from tasks.language_table.task import LanguageTableTask


class PushTestTask(LanguageTableTask):
    def __init__(self) -> None:
        super().__init__(blocks="block4", task="b2b")
        self.name = "push-test"

    def replica(self):
        return PushTestTask()


def make_env(**options):
    return TabletopEnv(PushTestTask(), **{"max_episode_steps": 30, **options})


def task_specs():
    return [TaskSpec(name="push-test", make_env=make_env,
                     make_oracle=lambda env, seed, **o: PushOracle(env, seed=seed, **o),
                     description="a test task of its own family", family="push_test",
                     image_size=(72, 128), framing="squash",
                     agent_defaults={"mode": "closed", "horizon": 5, "execute": 5})]
'''

SCRIPT = '''
import json, sys
from pathlib import Path

from agents.idm.model import IDMConfig
from agents.idm.train import train_idm
from agents.ship import ship
from agents.slotdit.diffusion import DiffusionConfig
from agents.slotdit.model import DiTConfig
from agents.slotdit.train import TrainConfig, train_slotdit
from agents.state_slots import state_slots
from sandbox import cli

work = Path(sys.argv[1])
assert cli.main(["generate", "--task", "push-test", "--episodes", "4", "--image-size", "32",
                 "--out", str(work / "data"), "--no-progress"]) == 0
lat = state_slots(work / "data", progress=False).save(work / "state.safetensors")
train_slotdit(lat, work / "dit", DiTConfig(preset="tiny", hidden=32, depth=1, heads=2, window=4),
              DiffusionConfig(window=4, history=2, sampling_steps=2),
              TrainConfig(steps=3, batch_size=4, val_episodes=1, val_sampling_steps=2,
                          warmup_steps=1), val_every=3, ckpt_every=3, progress=False)
train_idm(lat, work / "idm", IDMConfig(width=32, depth=1, heads=2, mlp=64), steps=3,
          batch_size=8, val_every=3, progress=False)
root = work / "checkpoints"
for run in ("dit", "idm"):
    ship(work / run, root / run, ["(test)"], {})
(root / "agents.json").write_text(json.dumps(
    {"push_test": {"slotdit-state": {"predictor": "dit", "idm": "idm"}}}))
'''


def test_a_new_task_family_runs_the_slotdit_agents_from_its_own_files(tmp_path):
    plugin = tmp_path / "plugin"
    (plugin / "push_test_task").mkdir(parents=True)
    (plugin / "push_test_task" / "__init__.py").write_text(PLUGIN)
    info = plugin / "push_test_task-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: push-test-task\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[sandbox.tasks]\npush_test = push_test_task:task_specs\n")
    env = {**os.environ, "PYTHONPATH": f"{plugin}:{ROOT}", "MUJOCO_GL": "egl",
           "SANDBOX_CHECKPOINTS": str(tmp_path / "checkpoints")}
    build = subprocess.run([sys.executable, "-c", textwrap.dedent(SCRIPT), str(tmp_path)],
                           cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stderr[-3000:]
    manifest = json.loads((tmp_path / "checkpoints" / "dit" / "manifest.json").read_text())
    assert manifest["task"] == "push-test"
    run = subprocess.run([sys.executable, "-m", "sandbox", "eval", "--task", "push-test",
                          "--agent", "slotdit-state", "--episodes", "1", "--max-steps", "6",
                          "--no-video", "--no-progress", "--out", str(tmp_path / "eval")],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    results = json.loads((tmp_path / "eval" / "results.json").read_text())
    settings = results["metadata"]["agent_settings"]
    settings = settings.get("push-test", settings)
    assert (settings["mode"], settings["horizon"], settings["execute"]) == ("closed", 5, 5)
    episode, = results["per_episode"]
    assert episode["task"] == "push-test" and episode["steps"] == 6
