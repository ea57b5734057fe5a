"""Evaluation and generation on Ray, on real local clusters: one started with ``ray start
--head`` on 127.0.0.1 by this module (stopped after), and ``ray.init`` local (``--ray local``).

Ray is the ``ray`` extra: without it these tests are skipped, unless ``SANDBOX_REQUIRE_RAY=1``
(set by ``.ci/run``, which installs the extra), where a missing Ray fails them.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sandbox.evaluate import EvalConfig, evaluate, task_episode_seed

if os.environ.get("SANDBOX_REQUIRE_RAY") == "1":
    import ray  # CI installs the extra: a missing Ray fails there, not skips
else:
    ray = pytest.importorskip("ray")

ROOT = Path(__file__).resolve().parents[2]
TASKS = "lt-block4-b2b,cliport-seen"


def _env(**extra: str) -> dict[str, str]:
    # PYTHONPATH: the subprocess (and the cluster's workers) import this checkout's code
    env = {**os.environ, "PYTHONPATH": str(ROOT), "RAY_USAGE_STATS_ENABLED": "0", **extra}
    return {k: v for k, v in env.items() if not k.startswith("SANDBOX_RAISE")} | extra


def _sandbox(*args: str, cwd: Path, **env: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "sandbox", *args], cwd=cwd, env=_env(**env),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _processes_titled(prefix: str) -> list[int]:
    """Pids of this machine's processes whose command line starts with ``prefix`` (Ray names
    a busy actor's process ``ray::Class.method``)."""
    pids = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            text = cmdline.read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:       # the process ended meanwhile
            continue
        if text.startswith(prefix):
            pids.append(int(cmdline.parent.name))
    return pids


def _kill_when(proc: subprocess.Popen, title: str, ready) -> int | None:
    """SIGKILL the first process titled ``title`` once ``ready()`` holds, while ``proc`` runs;
    its pid (None if there was none)."""
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        for pid in _processes_titled(title) if ready() else []:
            os.kill(pid, signal.SIGKILL)
            return pid
        time.sleep(0.01)
    return None


def _gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except OSError:
        return True
    return state == "Z"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A Ray head node on 127.0.0.1 with 2 CPUs, its address; stopped after the module."""
    ray_cli = str(Path(sys.executable).with_name("ray"))
    port = _free_port()
    temp = tmp_path_factory.mktemp("ray")
    start = subprocess.run(
        [ray_cli, "start", "--head", "--node-ip-address", "127.0.0.1", "--port", str(port),
         "--num-cpus", "2", "--include-dashboard", "false", "--disable-usage-stats",
         "--temp-dir", str(temp)],
        env=_env(), capture_output=True, text=True, timeout=180, check=False)
    assert start.returncode == 0, start.stdout[-2000:] + start.stderr[-2000:]
    try:
        yield f"127.0.0.1:{port}"
    finally:
        subprocess.run([ray_cli, "stop"], env=_env(), capture_output=True, timeout=120,
                       check=False)


def _results(out: Path) -> dict:
    return json.loads((out / "results.json").read_text())


def _videos(out: Path) -> dict[str, str]:
    """Each video's sha256 (LanguageTable's), or its frame count (CLIPort's: libx264 writes
    its 336-px-wide frames into different bytes from one encode to the next, even in one
    thread; docs/ray.md)."""
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() if p.name.startswith("lt-")
            else _frame_count(p) for p in out.glob("*.mp4")}


def _frame_count(path: Path) -> int:
    import av  # the video stack, only for CLIPort's videos

    with av.open(str(path)) as container:
        return sum(1 for _ in container.decode(video=0))


@pytest.fixture(scope="module")
def one_worker(tmp_path_factory):
    """The oracle on two tasks x 3 episodes in one process: the reference."""
    out = tmp_path_factory.mktemp("eval") / "one"
    evaluate(EvalConfig(tasks=tuple(TASKS.split(",")), out=out, episodes=3, progress=False))
    return out


def test_eval_on_a_ray_cluster_gives_the_one_worker_results_and_videos(cluster, one_worker,
                                                                         tmp_path):
    out = tmp_path / "ray"
    proc = _sandbox("eval", "--task", TASKS, "--agent", "oracle", "--episodes", "3",
                    "--out", str(out), "--ray", cluster, cwd=tmp_path)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-3000:]
    assert _results(out)["per_episode"] == _results(one_worker)["per_episode"]
    assert _videos(out) == _videos(one_worker)         # written by the driver, byte for byte
    assert "success=6/6" in err                           # the progress bar, as with workers
    meta = _results(out)["metadata"]
    assert meta["ray"]["address"] == cluster and meta["partial"] is False


def test_a_worker_killed_mid_run_is_restarted_and_the_results_are_the_same(cluster, one_worker,
                                                                          tmp_path):
    out = tmp_path / "killed"
    proc = _sandbox("eval", "--task", TASKS, "--agent", "oracle", "--episodes", "3",
                    "--out", str(out), "--ray", cluster, "--no-progress", cwd=tmp_path)
    # an actor inside an episode, once one episode is done
    killed = _kill_when(proc, "ray::EpisodeActor.run", lambda: list(out.glob("*.mp4")))
    _, err = proc.communicate(timeout=600)
    assert killed is not None, "no actor was found running an episode"
    assert proc.returncode == 0, err[-3000:]
    assert _gone(killed)
    assert _results(out)["per_episode"] == _results(one_worker)["per_episode"]
    assert _videos(out) == _videos(one_worker)


def test_an_episode_that_raises_stops_the_run_naming_task_episode_and_seed(cluster, tmp_path):
    out = tmp_path / "raises"
    proc = _sandbox("eval", "--task", "lt-block4-b2b", "--agent", "oracle", "--episodes", "4",
                    "--out", str(out), "--ray", cluster, "--no-progress", "--no-video",
                    cwd=tmp_path, SANDBOX_RAISE_AT="episode-step:12")
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 1
    line = err.strip().splitlines()[-1]
    assert line.startswith("sandbox eval: error: episode "), line
    episode = int(line.split("episode ")[1].split()[0])
    seed = task_episode_seed(0, "lt-block4-b2b", episode)
    assert f"of task 'lt-block4-b2b' (seed {seed}" in line and "InjectedFault" in line
    results = _results(out)                          # the finished episodes are kept
    assert results["metadata"]["partial"] is True
    assert {"task": "lt-block4-b2b", "episode": episode, "seed": seed} in \
        results["metadata"]["missing_episodes"]


def test_resources_the_cluster_lacks_are_refused_before_any_episode(cluster, tmp_path):
    out = tmp_path / "gpu"
    proc = _sandbox("eval", "--task", "lt-block4-b2b", "--episodes", "1", "--out", str(out),
                    "--ray", cluster, "--ray-gpus-per-task", "0.5", cwd=tmp_path)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 1
    assert "the Ray cluster has 2 CPUs and 0 GPUs" in err and "--ray-gpus-per-task" in err
    assert not (out / "results.json").exists()


def test_ray_and_local_workers_do_not_mix(tmp_path):
    proc = _sandbox("eval", "--task", "lt-block4-b2b", "--episodes", "1", "--out",
                    str(tmp_path / "x"), "--ray", "local", "--workers", "2", cwd=tmp_path)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2 and "do not mix" in err


def test_a_slotdit_agent_on_ray_local_gives_the_one_worker_results(tmp_path):
    """A SlotDiT agent in Ray actors (``ray.init`` local): its weights load in the actor, and
    every per-episode field is that of one process."""
    common = dict(tasks=("lt-block4-b2b",), agent="slotdit-state", episodes=2, max_steps=40,
                  agent_options=(("sampling_steps", "5"),), progress=False, video=False)
    local = evaluate(EvalConfig(out=tmp_path / "local", **common))
    on_ray = evaluate(EvalConfig(out=tmp_path / "ray", ray="local", **common))
    assert on_ray["per_episode"] == local["per_episode"]
    assert on_ray["metadata"]["agent_settings"] == local["metadata"]["agent_settings"]
    assert not ray.is_initialized()                   # the run's own Ray instance is stopped


# -- generate -------------------------------------------------------------------------------
def _file_hashes(root: Path) -> dict[str, str]:
    """sha256 of every dataset file (the staged shards left aside), by relative path."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*"))
            if p.is_file() and "staging" not in p.relative_to(root).parts
            and p.name != ".sandbox.lock"}


def _generate_args(out: Path, *extra: str) -> list[str]:
    return ["generate", "--task", "lt-block4-b2b", "--episodes", "6", "--out", str(out),
            "--image-size", "32", "--shard-attempts", "2", "--no-progress", *extra]


@pytest.fixture(scope="module")
def generated_locally(tmp_path_factory):
    root = tmp_path_factory.mktemp("gen")
    proc = _sandbox(*_generate_args(root / "local"), cwd=root)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-2000:]
    return root / "local"


def test_generate_on_a_ray_cluster_writes_the_local_bytes(cluster, generated_locally, tmp_path):
    proc = _sandbox(*_generate_args(tmp_path / "ray", "--ray", cluster), cwd=tmp_path)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-2000:]
    assert _file_hashes(tmp_path / "ray") == _file_hashes(generated_locally)


def test_generate_on_ray_local_reports_each_attempt(generated_locally, tmp_path):
    from sandbox.dataset.generator import GenerateConfig, generate  # the video stack

    seen = []
    generate(GenerateConfig(task="lt-block4-b2b", out=tmp_path / "local-ray", episodes=6,
                            image_size=(32, 32), shard_attempts=2, ray="local",
                            progress=False), on_progress=seen.append)
    assert _file_hashes(tmp_path / "local-ray") == _file_hashes(generated_locally)
    attempts = [p.attempts for p in seen]
    assert attempts == sorted(attempts) and len(set(attempts)) >= 6   # per attempt, in order


def test_generate_with_its_driver_killed_resumes_to_the_same_bytes(cluster, generated_locally,
                                                                   tmp_path):
    root = tmp_path / "resumed"
    proc = _sandbox(*_generate_args(root, "--ray", cluster), cwd=tmp_path)
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if (root / "staging" / "shard-00000").is_dir():
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (root / "meta" / "info.json").exists()     # killed before the end
    again = _sandbox(*_generate_args(root, "--ray", cluster), cwd=tmp_path)
    _, err = again.communicate(timeout=600)
    assert again.returncode == 0, err[-2000:]
    assert _file_hashes(root) == _file_hashes(generated_locally)


def test_a_shard_worker_killed_mid_run_is_rerun_and_the_bytes_are_the_same(
        cluster, generated_locally, tmp_path):
    root = tmp_path / "killed"
    proc = _sandbox(*_generate_args(root, "--ray", cluster), cwd=tmp_path)
    # a worker inside a shard, while the shard is being written
    killed = _kill_when(proc, "ray::_ray_shard", lambda: (root / "staging").is_dir() and list(
        (root / "staging").glob("*.tmp")))
    _, err = proc.communicate(timeout=600)
    assert killed is not None, "no worker was found running a shard"
    assert proc.returncode == 0, err[-2000:]
    assert _gone(killed)
    assert _file_hashes(root) == _file_hashes(generated_locally)


def test_a_shard_that_raises_stops_generate_naming_shard_attempt_and_seed(cluster, tmp_path):
    proc = _sandbox(*_generate_args(tmp_path / "raises", "--ray", cluster), cwd=tmp_path,
                    SANDBOX_RAISE_AT="shard-episode")
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 1
    line = err.strip().splitlines()[-1]
    assert line.startswith("sandbox generate: error: attempt "), line
    assert "of task 'lt-block4-b2b' failed: InjectedFault" in line and "(seed " in line


def test_without_ray_the_error_says_how_to_install_it(monkeypatch, tmp_path):
    from sandbox.ray_cluster import RayUnavailableError

    monkeypatch.setitem(sys.modules, "ray", None)        # as if the extra were not installed
    with pytest.raises(RayUnavailableError, match=r"pip install 'slotdit-sandbox\[ray\]'"):
        evaluate(EvalConfig(tasks=("lt-block4-b2b",), out=tmp_path / "x", episodes=1,
                            ray="local", progress=False, video=False))


def test_a_suite_runs_on_ray_as_one_job_with_the_local_results(tmp_path):
    from sandbox.suites import get_suite  # the suites' entry points

    suite = get_suite("paper-control")
    common = dict(tasks=suite.tasks, suite=suite.name, episodes=1, progress=False, video=False)
    local = evaluate(EvalConfig(out=tmp_path / "local", **common))
    on_ray = evaluate(EvalConfig(out=tmp_path / "ray", ray="local", **common))
    assert [e["task"] for e in on_ray["per_episode"]] == list(suite.tasks)
    assert on_ray["per_episode"] == local["per_episode"]
    assert on_ray["reference"] == local["reference"]        # the paper's figures beside ours
