"""A run's results survive its end: an unwritable --out is refused before the first episode,
Ctrl-C and SIGTERM write the finished episodes (marked partial), ``--resume`` runs only the
missing ones into the results of one uninterrupted run, and one writer holds an output folder
at a time (a second ``sandbox eval`` or ``sandbox generate`` into it fails at once, naming the
first one's pid). Real processes, real signals, real files."""

from __future__ import annotations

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
LOCK = ".sandbox.lock"     # sandbox.output_lock.LOCK_NAME
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def _args(out: str, *extra: str, episodes: int = 8) -> list[str]:
    return [sys.executable, "-m", "sandbox", "eval", "--task", TASK, "--agent", "random",
            "--episodes", str(episodes), "--seed", "3", "--max-steps", "30", "--no-progress",
            "--out", out, *extra]


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(args, cwd=cwd, env=ENV, capture_output=True, text=True, timeout=600)


def _results(folder: Path) -> dict:
    return json.loads((folder / "results.json").read_text())


def _videos(folder: Path) -> list[Path]:
    return [p for p in folder.glob("*.mp4") if not p.name.startswith(".")]


@pytest.fixture
def read_only(tmp_path):
    """A folder nobody may write into (root too: it is also made immutable)."""
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    immutable = os.geteuid() == 0
    if immutable:
        if shutil.which("chattr") is None:
            pytest.skip("running as root without chattr: no folder is unwritable")
        subprocess.run(["chattr", "+i", str(folder)], check=True)
    yield folder
    if immutable:
        subprocess.run(["chattr", "-i", str(folder)], check=True)
    folder.chmod(0o755)


def test_an_unwritable_out_is_refused_before_the_first_episode(read_only, tmp_path):
    start = time.monotonic()
    proc = _run(_args(str(read_only), "--no-video", episodes=50), cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert f"cannot write into output folder {read_only}" in proc.stderr
    assert "Traceback" not in proc.stderr and time.monotonic() - start < 120
    (tmp_path / "afile").write_text("x")
    proc = _run(_args("afile", episodes=1), cwd=tmp_path)
    assert proc.returncode == 2 and "output folder afile is a file" in proc.stderr
    assert "Traceback" not in proc.stderr and (tmp_path / "afile").read_text() == "x"


def _hear_ctrl_c() -> None:
    """In the child: SIGINT as at a terminal, even where the tests run in the background
    (which ignores it, and Python then keeps it ignored)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _interrupt(args: list[str], cwd: Path, out: Path, sig: int, after: int) -> int:
    """Start ``args``, send ``sig`` once ``after`` episodes' videos are written; its rc."""
    proc = subprocess.Popen(args, cwd=cwd, env=ENV, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, preexec_fn=_hear_ctrl_c)
    try:
        deadline = time.monotonic() + 300
        while not (out.is_dir() and len(_videos(out)) >= after):
            assert proc.poll() is None, f"it ended first: {proc.stderr.read()}"
            assert time.monotonic() < deadline, "no episode finished"
            time.sleep(0.05)
        proc.send_signal(sig)
        rc = proc.wait(timeout=120)
        assert "Traceback" not in proc.stderr.read()
        return rc
    finally:
        proc.kill()


def _check_partial(out: Path, planned: int) -> dict:
    results = _results(out)
    meta, done = results["metadata"], results["per_episode"]
    assert meta["partial"] is True and done and meta["missing_episodes"]
    ran = {e["episode"] for e in done}
    missing = {m["episode"] for m in meta["missing_episodes"]}
    assert not ran & missing and ran | missing == set(range(planned))
    assert all((out / e["video"]).is_file() for e in done)
    assert results["per_task"][TASK]["episodes"] == len(done)
    assert "partial" in (out / "results.md").read_text()
    return results


def test_ctrl_c_saves_the_finished_episodes_and_resume_finishes_the_run(tmp_path):
    out = tmp_path / "run"
    assert _interrupt(_args("run"), tmp_path, out, signal.SIGINT, after=2) == 130
    partial = _check_partial(out, 8)
    proc = _run(_args("run"), cwd=tmp_path)         # without --resume: refused, nothing lost
    assert proc.returncode == 2 and "--resume" in proc.stderr
    assert _results(out) == partial
    proc = _run(_args("run", "--resume", "--max-steps", "31"), cwd=tmp_path)
    assert proc.returncode == 2 and "max_steps 30 (now 31)" in proc.stderr
    proc = _run(_args("run", "--resume", "--workers", "2"), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    resumed = _results(out)
    assert resumed["metadata"]["partial"] is False
    assert resumed["metadata"]["missing_episodes"] == []
    assert resumed["metadata"]["resumed_episodes"] == len(partial["per_episode"])
    _run(_args("whole"), cwd=tmp_path).check_returncode()
    whole = _results(tmp_path / "whole")
    assert resumed["per_episode"] == whole["per_episode"]
    for key in ("episodes", "successes", "mean_steps", "avg_sum_reward"):
        assert resumed["per_task"][TASK][key] == whole["per_task"][TASK][key]
    assert sorted(p.name for p in _videos(out)) == sorted(p.name for p in _videos(tmp_path / "whole"))
    assert not [p for p in out.iterdir() if p.name.startswith(".") and p.name != LOCK]
    proc = _run(_args("run", "--resume", "--workers", "2"), cwd=tmp_path)   # nothing to run
    assert proc.returncode == 0, proc.stderr
    assert _results(out)["per_episode"] == whole["per_episode"]
    assert _results(out)["metadata"]["resumed_episodes"] == 8


def test_sigterm_saves_the_finished_episodes(tmp_path):
    out = tmp_path / "run"
    rc = _interrupt(_args("run", "--workers", "2"), tmp_path, out, signal.SIGTERM, after=2)
    assert rc == 128 + signal.SIGTERM
    partial = _check_partial(out, 8)
    proc = _run(_args("run", "--resume", "--workers", "2"), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    resumed = _results(out)
    assert resumed["metadata"]["partial"] is False
    assert all(e in resumed["per_episode"] for e in partial["per_episode"])
    # a worker stopped while writing its video left a temporary file: the next run removes it
    assert not [p for p in out.iterdir() if p.name.startswith(".") and p.name != LOCK]


def _holding(args: list[str], cwd: Path, out: Path) -> subprocess.Popen:
    """``args`` started and holding the lock on ``out`` (its pid in the lock file)."""
    proc = subprocess.Popen(args, cwd=cwd, env=ENV, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    lock = out / LOCK
    while not (lock.exists() and lock.read_text().strip() == str(proc.pid)):
        assert proc.poll() is None and time.monotonic() < deadline, "it never took the lock"
        time.sleep(0.05)
    return proc


@pytest.mark.parametrize("command", ["eval", "generate"])
def test_a_second_writer_into_the_same_folder_fails_fast(command, tmp_path):
    if command == "eval":
        first, second = _args("out", episodes=200), _args("out", "--agent", "oracle")
    else:
        first = second = [sys.executable, "-m", "sandbox", "generate", "--task", TASK,
                          "--episodes", "200", "--image-size", "32", "--no-progress",
                          "--out", "out"]
    proc = _holding(first, tmp_path, tmp_path / "out")
    try:
        started = time.monotonic()
        other = subprocess.run(second, cwd=tmp_path, env=ENV, capture_output=True, text=True,
                               timeout=120)
        assert other.returncode == 1, other.stderr
        assert f"pid {proc.pid}" in other.stderr and "out" in other.stderr
        assert "Traceback" not in other.stderr and time.monotonic() - started < 120
        assert proc.poll() is None                   # the first one runs on, undisturbed
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=120)
