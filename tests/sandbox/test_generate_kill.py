"""Killing ``sandbox generate`` at every stage boundary, for real: the run SIGKILLs itself there
(the ``SANDBOX_KILL_AT`` test hook), then the same command again gives exactly the dataset an
uninterrupted run gives, byte for byte; and a killed run's workers die with it."""

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TASK = "lt-block4-b2b"

# Stage boundaries (see sandbox.faults.fault_point): writing a shard, then finalize, and the
# temporary files of atomic writes (the 1st: generate.json, the 3rd: a shard's second file;
# in a run that only finalizes, the 2nd: the first extras file, the 11th: meta/info.json).
SHARD_STAGES = ["shard-episode", "shard-video", "shard-frames", "shard-episodes",
                "shard-summary", "shard-recorded", "shard-renamed", "shard-renamed:2",
                "atomic-write:1", "atomic-write:3"]
FINALIZE_STAGES = ["finalize-begin", "finalize-data", "finalize-extras", "finalize-video",
                   "finalize-video:2", "finalize-episodes", "finalize-tasks", "finalize-stats",
                   "finalize-stale", "finalize-info", "atomic-write:2", "atomic-write:11"]
WORKER_STAGES = ["shard-episode", "shard-summary", "shard-recorded", "shard-renamed",
                 "atomic-write:2"]


def _generate(out: Path, *, workers: int = 1, episodes: int = 3,
              kill_at: str | None = None) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    env.pop("SANDBOX_KILL_AT", None)
    if kill_at is not None:
        env["SANDBOX_KILL_AT"] = kill_at
    return subprocess.Popen(
        [sys.executable, "-m", "sandbox", "generate", "--task", TASK, "--episodes",
         str(episodes), "--out", str(out), "--image-size", "32", "--shard-attempts", "2",
         "--workers", str(workers), "--no-progress"],
        cwd=out.parent, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True)


def _hashes(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict[str, str]:
    root = tmp_path_factory.mktemp("kill") / "clean"
    proc = _generate(root)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-2000:]
    return _hashes(root)


def _check_like_reference(root: Path, reference: dict[str, str],
                          legacy: tuple[int, ...] = ()) -> None:
    """Every file outside ``staging/`` byte-identical to the uninterrupted run's, the staged
    shards the dataset uses too (the summary of a ``legacy`` shard beside its folder); no
    temporary file anywhere; 3 episodes."""
    got = _hashes(root)
    for shard in legacy:
        got[f"staging/shard-{shard:05d}/attempts.json"] = got.pop(
            f"staging/shard-{shard:05d}.json")
    outside = {k: v for k, v in got.items() if not k.startswith("staging/")}
    assert outside == {k: v for k, v in reference.items() if not k.startswith("staging/")}
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["total_episodes"] == 3
    for shard in info["sandbox"]["shards"]:
        prefix = f"staging/shard-{shard:05d}/"
        mine = {k: v for k, v in got.items() if k.startswith(prefix)}
        assert mine == {k: v for k, v in reference.items() if k.startswith(prefix)}, shard
    assert not [k for k in got if ".tmp" in k or k.endswith(".old")], got.keys()


@pytest.fixture(scope="module")
def staged(tmp_path_factory) -> Path:
    """A run killed as finalize begins: every shard it needs is staged, no dataset yet."""
    root = tmp_path_factory.mktemp("staged") / "ds"
    proc = _generate(root, kill_at="finalize-begin")
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == -signal.SIGKILL, err[-2000:]
    return root


def _kill_then_resume(tmp_path: Path, reference: dict[str, str], stage: str,
                      workers: int, start: Path | None = None) -> None:
    root = tmp_path / "ds"
    if start is not None:
        shutil.copytree(start, root)
    proc = _generate(root, workers=workers, kill_at=stage)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == -signal.SIGKILL, f"not killed at {stage}: {err[-2000:]}"
    again = _generate(root, workers=workers)
    _, err = again.communicate(timeout=600)
    assert again.returncode == 0, f"resume after a kill at {stage}: {err[-2000:]}"
    _check_like_reference(root, reference)


@pytest.mark.parametrize("stage", SHARD_STAGES)
def test_a_kill_at_any_stage_then_the_same_command_gives_the_same_bytes(
        stage, reference, tmp_path):
    _kill_then_resume(tmp_path, reference, stage, workers=1)


@pytest.mark.parametrize("stage", FINALIZE_STAGES)
def test_a_kill_in_finalize_then_the_same_command_gives_the_same_bytes(
        stage, reference, staged, tmp_path):
    """From a copy of ``staged`` (its shards done, so the runs only finalize)."""
    _kill_then_resume(tmp_path, reference, stage, workers=1, start=staged)


def test_a_dataset_staged_by_an_earlier_version_resumes(reference, staged, tmp_path):
    """Earlier versions kept a shard's summary beside its folder and wrote it after the rename,
    so a kill between the two left a folder without one: the first shard as they left it,
    the second killed there. The same command reruns the second and gives the same bytes."""
    root = tmp_path / "ds"
    shutil.copytree(staged, root)
    first, second = root / "staging" / "shard-00000", root / "staging" / "shard-00001"
    (first / "attempts.json").rename(root / "staging" / "shard-00000.json")
    (second / "attempts.json").unlink()
    proc = _generate(root)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-2000:]
    _check_like_reference(root, reference, legacy=(0,))  # shard 0 taken as it was
    assert (second / "attempts.json").is_file()                # written again


@pytest.mark.parametrize("stage", WORKER_STAGES)
def test_a_kill_in_a_worker_at_any_stage_then_the_same_command_gives_the_same_bytes(
        stage, reference, tmp_path):
    _kill_then_resume(tmp_path, reference, stage, workers=2)


def _children(pid: int) -> set[int]:
    """The pids of the live processes whose parent is ``pid``."""
    out = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            out.add(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _snapshot(root: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in sorted(root.rglob("*")) if p.exists()}


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_the_workers_of_a_killed_run_die_with_it_and_write_nothing_after(tmp_path):
    """SIGKILL the main process of a two-worker run while both write shards: its workers are
    gone within 2 s, and no file under the dataset changes after that."""
    root = tmp_path / "ds"
    proc = _generate(root, workers=2, episodes=12)
    deadline = time.time() + 300
    workers: set[int] = set()
    while time.time() < deadline and proc.poll() is None:
        workers = _children(proc.pid)
        if len(workers) >= 2 and len(list((root / "staging").glob("*.tmp"))) >= 1:
            break
        time.sleep(0.05)
    assert proc.poll() is None and len(workers) >= 2, "no two workers writing shards"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    gone_by = time.time() + 2
    while time.time() < gone_by and any(map(_alive, workers)):
        time.sleep(0.05)
    left = [pid for pid in workers if _alive(pid)]
    for pid in left:
        os.kill(pid, signal.SIGKILL)  # this test's own orphans: leave no process behind
    assert not left, f"workers {left} outlived the killed main process"
    before = _snapshot(root)
    time.sleep(4)
    assert _snapshot(root) == before


_WATCHED_CHILD = """
import os, threading, time
from sandbox.dataset.generator import _watch_parent
threading.Thread(target=_watch_parent, args=(os.getppid(), 0.05), daemon=True).start()
print("watching", flush=True)
time.sleep(60)
"""
_PARENT = """
import subprocess, sys, time
child = subprocess.Popen([sys.executable, "-c", sys.argv[1]], stdout=subprocess.PIPE, text=True)
child.stdout.readline()
print(child.pid, flush=True)
time.sleep(60)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_where_there_is_no_parent_death_signal_a_thread_ends_the_orphan(tmp_path):
    """The fallback of platforms without prctl: a worker's thread watching its parent pid
    ends the process within a moment of its parent's SIGKILL."""
    parent = subprocess.Popen([sys.executable, "-c", _PARENT, _WATCHED_CHILD], cwd=tmp_path,
                              env={**os.environ, "PYTHONPATH": str(ROOT)},
                              stdout=subprocess.PIPE, text=True, start_new_session=True)
    child = int(parent.stdout.readline())
    assert _alive(child)
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    gone_by = time.time() + 2
    while time.time() < gone_by and _alive(child):
        time.sleep(0.05)
    if _alive(child):
        os.kill(child, signal.SIGKILL)
        pytest.fail("the watched child outlived its parent")
