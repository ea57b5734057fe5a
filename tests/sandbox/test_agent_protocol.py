"""The agent protocol: hooks with defaults, factories that name their options, plain-function
plugins, suites and descriptions from entry points, progress within episodes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np
import pytest

import sandbox  # noqa: F401  (GL backend before mujoco)
from sandbox import suites as suites_module
from sandbox.agent import (NO_PREFERENCE, Agent, AgentAdapter, AgentFactory, FunctionFactory,
                           as_agent)
from sandbox.evaluate import EvalConfig, _iter_results, evaluate, plan_episodes
from sandbox.registry import agent_description, agents, get_task, make_agent
from sandbox.suites import SUITE_GROUP, get_suite, suites

TASK = "lt-block4-b2b"
ROOT = Path(__file__).resolve().parents[2]


def sandbox_cli(*args: str, cwd: Path, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sandbox", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


class _Still(Agent):
    def reset(self, obs, info) -> None:
        pass

    def act(self, obs) -> np.ndarray:
        return np.zeros(2, dtype=np.float32)


class _Duck:
    """Not an Agent: only reset and act."""

    def reset(self, obs, info) -> None:
        self.reset_called = True

    def act(self, obs) -> np.ndarray:
        return np.zeros(2, dtype=np.float32)


def test_agent_hooks_have_defaults_and_objects_are_adapted_once():
    agent = _Still()
    frames = [np.zeros((2, 2, 3), np.uint8)]
    assert agent.settings() is None and agent.timings() == {} and agent.close() is None
    assert agent.video_frames(frames) is frames
    assert as_agent(agent) is agent
    duck = _Duck()
    wrapped = as_agent(duck)
    assert isinstance(wrapped, AgentAdapter) and as_agent(wrapped) is wrapped
    wrapped.reset({}, {})
    assert duck.reset_called and wrapped.act({}).shape == (2,) and wrapped.timings() == {}
    with pytest.raises(TypeError, match="needs reset"):
        as_agent(object())
    with pytest.raises(TypeError):
        Agent()  # reset and act are abstract


def test_factory_hooks_default_and_options_are_checked():
    class Still(AgentFactory):
        description = "stands still"
        options = ("speed",)

        def __call__(self, env, seed, **options):
            self.check_options(options)
            return _Still()

    factory, task = Still(), get_task(TASK)
    assert factory.observation_size(task) is NO_PREFERENCE
    assert factory.observation_framing(task) is None and factory.provenance(task) is None
    factory.check_options({"speed": "1"})
    with pytest.raises(ValueError, match=r"unknown agent options \['pace'\]; valid: speed"):
        factory.check_options({"pace": "1", "speed": "2"})
    plain = FunctionFactory(lambda env, seed, **o: _Duck())
    plain.check_options({"anything": "1"})               # the function judges its own options
    assert isinstance(plain(None, 0), AgentAdapter)


def test_registered_agents_are_factories_with_descriptions():
    table = agents()
    assert all(isinstance(f, AgentFactory) for f in table.values())
    assert agent_description("random").startswith("uniform random actions")
    assert table["slotdit"].options and "sampling_steps" in table["slotdit"].options
    env = get_task(TASK).make_env(image_size=None)
    try:
        with pytest.raises(ValueError, match=r"unknown agent options \['x'\]; valid: none"):
            make_agent("random", get_task(TASK), env, 0, {"x": "1"})
        assert isinstance(make_agent("oracle", get_task(TASK), env, 0), Agent)
    finally:
        env.close()


def test_unknown_agent_option_is_refused_before_the_out_folder_exists(tmp_path):
    for agent, option, message in (("random", "foo=1", "unknown agent options ['foo']; valid: "
                                    "none"),
                                   ("oracle", "pace=slow", "does not take ['pace']")):
        proc = sandbox_cli("eval", "--task", TASK, "--agent", agent, "--agent-option", option,
                           "--out", "o", cwd=tmp_path)
        assert proc.returncode == 2, proc.stderr
        assert message in proc.stderr and "Traceback" not in proc.stderr
        assert "0/" not in proc.stderr                   # no progress bar was started
        assert not (tmp_path / "o").exists()
    with pytest.raises(ValueError, match="unknown agent options"):   # the API refuses it too
        evaluate(EvalConfig(tasks=(TASK,), out=tmp_path / "api", agent="random",
                            agent_options=(("foo", "1"),), progress=False))
    assert not (tmp_path / "api").exists()


def _plain_plugin(root: Path) -> None:
    """A third-party package registering a plain function (no AgentFactory) as an agent."""
    (root / "plain_plugin.py").write_text(textwrap.dedent('''
        import numpy as np


        class Still:
            def reset(self, obs, info):
                pass

            def act(self, obs):
                return np.zeros(2, dtype=np.float32)


        def make_still(env, seed, **options):
            """Stands still: a plain-function plugin.

            More words."""
            if options:
                raise ValueError(f"still takes no options, got {sorted(options)}")
            return Still()
    '''))
    info = root / "plain_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: plain-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[sandbox.agents]\nstill = plain_plugin:make_still\n")


def test_a_plain_function_factory_still_works(tmp_path):
    plugin = tmp_path / "plugin"
    plugin.mkdir()
    _plain_plugin(plugin)
    env = {**os.environ, "PYTHONPATH": f"{plugin}:{ROOT}"}
    listed = sandbox_cli("list", cwd=tmp_path, env=env)
    assert listed.returncode == 0, listed.stderr
    assert any(line.split()[:1] == ["still"] and "Stands still: a plain-function plugin." in line
               for line in listed.stdout.splitlines())
    proc = sandbox_cli("eval", "--task", TASK, "--agent", "still", "--episodes", "2",
                       "--max-steps", "3", "--no-video", "--out", "o", cwd=tmp_path, env=env)
    assert proc.returncode == 0, proc.stderr
    results = json.loads((tmp_path / "o" / "results.json").read_text())
    assert [e["steps"] for e in results["per_episode"]] == [3, 3]
    assert results["metadata"]["agent_settings"] == {TASK: None}
    assert results["metadata"]["agent_checkpoints"] == {TASK: None}
    bad = sandbox_cli("eval", "--task", TASK, "--agent", "still", "--agent-option", "x=1",
                      "--out", "b", cwd=tmp_path, env=env)   # its own check, at build time
    assert bad.returncode == 1 and "still takes no options" in bad.stderr


def test_suites_come_from_the_entry_point():
    points = {ep.name: ep for ep in entry_points(group=SUITE_GROUP)}
    assert points["paper"].value == "agents.suites:suites"
    assert [s.name for s in points["paper"].load()()] == ["paper-control", "ood", "ood-cliport"]
    assert get_suite("paper-control") is suites()["paper-control"]
    suite = get_suite("paper-control")
    assert suite.episodes == 200 and len(suite.tasks) == 8
    assert suite.reference["slotdit"]["lt-block4-b2b"] == 74.5
    assert suite.reference["gt-slots"]["cliport-seen"] == 87.0
    core = Path(suites_module.__file__).read_text()        # the core holds no paper's figures
    assert "Plepi" not in core and "74.5" not in core and "SUITES" not in core
    with pytest.raises(KeyError, match="valid suites: ood, ood-cliport, paper-control"):
        get_suite("nope")


def test_cli_list_gives_agents_descriptions_and_tasks_all_tags(tmp_path):
    proc = sandbox_cli("list", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = {line.split()[0]: line for line in proc.stdout.splitlines()
             if line.startswith("  ")}
    for name in agents():
        assert lines[name].split(maxsplit=1)[1:] == [agent_description(name)]
    for name in ("lt-nchoosek-test-b2bR", "cliport-unseen-val"):
        assert all(tag in lines[name] for tag in get_task(name).tags)
    assert "paper-control" in lines


def test_import_tasks_registers_the_gymnasium_ids(tmp_path):
    snippet = textwrap.dedent("""
        import gymnasium as gym
        import tasks
        env = gym.make("LanguageTable-v0")
        env.close()
        env = gym.make("PutBlockInBowl-v0", image_size=None)
        env.close()
        print("ok")
    """)
    proc = subprocess.run([sys.executable, "-c", snippet], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr


@pytest.mark.parametrize("workers", [1, 2])
def test_steps_are_reported_within_episodes(workers, tmp_path):
    config = EvalConfig(tasks=(TASK,), out=tmp_path, agent="random", episodes=2, max_steps=4,
                        workers=workers, video=False, progress=False)
    heard: dict[tuple[str, int], list[int]] = {}
    results = list(_iter_results(config, plan_episodes(config),
                                 lambda task, ep, steps: heard.setdefault((task, ep), [])
                                 .append(steps), every=0.0))
    assert {(TASK, e["entry"]["episode"]): list(range(1, e["entry"]["steps"] + 1))
            for e in results} == {k: sorted(v) for k, v in heard.items()}


def test_the_progress_bar_shows_the_running_episode(tmp_path, capsys):
    evaluate(EvalConfig(tasks=(TASK,), out=tmp_path, agent="random", episodes=1, max_steps=3,
                        video=False))
    err = capsys.readouterr().err
    assert "running=ep0:1" in err and ("success=1/1" in err or "success=0/1" in err)
