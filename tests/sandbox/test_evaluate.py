"""The eval CLI: Wilson intervals, seeds, episodes, videos and `sandbox eval` end to end."""

from __future__ import annotations

import importlib.util
import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import sandbox  # noqa: F401  (GL backend before mujoco)
from sandbox.distance_plot import read_distances
from sandbox.episode import EpisodeSpec, instruction_text, run_episode
from sandbox.evaluate import (
    EpisodeRunner, EvalConfig, EvalConfigError, check_config, episode_seed,
    failures_goal_distance, parse_tasks, plan_episodes,
)
from sandbox.output_lock import LOCK_NAME
from sandbox.registry import UnknownNameError, get_task, make_agent
from sandbox.video import write_video
from sandbox.wilson import wilson_interval

av = pytest.importorskip("av")

TASK = "lt-block4-b2b"
MAX_STEPS = 15
HAS_ORACLE = importlib.util.find_spec("tasks.language_table.oracle") is not None
ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}   # this checkout's code, from any cwd


def sandbox_cli(*args: str, cwd: Path, check: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, "-m", "sandbox", *args], cwd=cwd, env=ENV,
                          capture_output=True, text=True, timeout=600)
    if check and proc.returncode != 0:
        raise AssertionError(f"sandbox {' '.join(args)} failed ({proc.returncode}):\n"
                             f"{proc.stdout}\n{proc.stderr}")
    return proc


def decode(path: Path) -> list[np.ndarray]:
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264"
        assert stream.codec_context.pix_fmt == "yuv420p"
        assert stream.average_rate == 10
        return [f.to_ndarray(format="rgb24") for f in container.decode(stream)]


# -- Wilson -------------------------------------------------------------------------------
@pytest.mark.parametrize("k, n, expected", [
    (0, 10, (0.0, 0.2775)),
    (5, 10, (0.2366, 0.7634)),
    (10, 10, (0.7225, 1.0)),
    (1, 20, (0.0089, 0.2361)),
    (0, 1, (0.0, 0.7935)),
])
def test_wilson_interval_known_values(k, n, expected):
    low, high = wilson_interval(k, n)
    assert low == pytest.approx(expected[0], abs=1e-4)
    assert high == pytest.approx(expected[1], abs=1e-4)
    assert 0.0 <= low <= k / n <= high <= 1.0


def test_wilson_interval_edges():
    assert wilson_interval(0, 0) == (0.0, 1.0)
    lo90, hi90 = wilson_interval(5, 10, z=1.645)
    lo95, hi95 = wilson_interval(5, 10)
    assert lo95 < lo90 < 0.5 < hi90 < hi95
    for bad in [(-1, 10), (11, 10), (0, -1)]:
        with pytest.raises(ValueError):
            wilson_interval(*bad)


# -- seeds, specs, config ----------------------------------------------------------------
def test_episode_seeds_are_deterministic_and_distinct():
    seeds = {episode_seed(0, t, e) for t in ("lt-block4-b2b", "lt-block8-b2b") for e in range(50)}
    assert len(seeds) == 100
    assert episode_seed(0, TASK, 3) == episode_seed(0, TASK, 3)
    assert episode_seed(0, TASK, 3) != episode_seed(1, TASK, 3)
    assert all(0 <= s < 2**32 for s in seeds)
    spec = EpisodeSpec(TASK, "random", seed=7, max_steps=5)
    assert spec.agent_seed != spec.seed
    assert spec.agent_seed == EpisodeSpec(TASK, "x", seed=7, max_steps=9).agent_seed
    with pytest.raises(ValueError):
        EpisodeSpec(TASK, "random", seed=0, max_steps=0)


def test_check_config_rejects_bad_input(tmp_path):
    ok = EvalConfig(tasks=(TASK,), out=tmp_path, agent="random", episodes=1)
    check_config(ok)
    assert parse_tasks(" a, b,,a ") == ("a", "b")
    for change in [dict(episodes=0), dict(workers=0), dict(max_steps=-1), dict(seed=-1),
                   dict(tasks=()), dict(image_size=(0, 5))]:
        with pytest.raises(EvalConfigError):
            check_config(dataclasses.replace(ok, **change))
    with pytest.raises(UnknownNameError, match="valid tasks: .*lt-block4-b2b"):
        check_config(dataclasses.replace(ok, tasks=("nope",)))
    with pytest.raises(UnknownNameError, match="valid agents: .*random"):
        check_config(dataclasses.replace(ok, agent="nope"))


def test_instruction_text_decodes_byte_arrays():
    codes = np.zeros(512, dtype=np.int32)
    codes[:5] = list(b"push ")
    assert instruction_text(codes) == "push "
    assert instruction_text(b"hi\0\0") == "hi"
    assert instruction_text("hi") == "hi"


# -- episode and video --------------------------------------------------------------------
def test_run_episode_records_one_frame_per_step_plus_reset():
    task = get_task(TASK)
    env = task.make_env(render_mode="rgb_array", image_size=None, render_size=(60, 80),
                        max_episode_steps=50)
    try:
        spec = EpisodeSpec(TASK, "random", seed=3, max_steps=4)
        agent = make_agent("random", task, env, spec.agent_seed)
        result = run_episode(spec, env, agent, record_video=True)
        assert result.steps == 4 and not result.success  # spec.max_steps caps a longer env
        assert len(result.frames) == result.steps + 1
        assert result.frames[0].shape == (60, 80, 3) and result.frames[0].dtype == np.uint8
        assert result.instruction and result.seed == 3 and result.wall_s > 0
        again = run_episode(spec, env, make_agent("random", task, env, spec.agent_seed), False)
        assert again.frames is None and again.record() == result.record()
        # the goal distance at the end is the env's own, and the closest is over every step
        agent = make_agent("random", task, env, spec.agent_seed)
        obs, info = env.reset(seed=3)
        agent.reset(obs, info)
        distances = [info["goal_distance"]]
        for _ in range(4):
            obs, _, _, _, info = env.step(agent.act(obs))
            distances.append(info["goal_distance"])
        assert result.goal_distance == pytest.approx(distances[-1])
        assert result.start_goal_distance == pytest.approx(distances[0])
        assert result.closest_goal_distance == pytest.approx(min(distances))
    finally:
        env.close()


def test_failures_goal_distance_takes_medians_of_failed_episodes_only():
    def entry(success, start, final, closest):
        return {"success": success, "start_goal_distance": start, "goal_distance": final,
                "closest_goal_distance": closest}

    entries = [entry(False, 0.2, 0.30, 0.10), entry(False, 0.3, 0.10, 0.02),
               entry(False, 0.1, 0.20, 0.06), entry(True, 0.4, 0.01, 0.01)]
    assert failures_goal_distance(entries) == {
        "episodes": 3, "median_start_m": pytest.approx(0.2), "median_final_m": pytest.approx(0.20),
        "median_closest_m": pytest.approx(0.06)}
    assert failures_goal_distance(entries[3:]) is None              # nothing failed
    assert failures_goal_distance([entry(False, None, None, None)]) is None   # a task without one
    assert failures_goal_distance([{"success": False}]) is None      # results written before


def test_write_video_pads_odd_sizes_and_is_atomic(tmp_path):
    frames = [np.full((31, 45, 3), 10 * i, np.uint8) for i in range(7)]
    path = write_video(tmp_path / "v.mp4", frames, caption="push the red moon to the blue cube")
    decoded = decode(path)
    assert len(decoded) == 7
    assert decoded[0].shape[0] % 2 == 0 and decoded[0].shape[1] == 46
    assert decoded[0].shape[0] > 32  # the caption band went under the picture
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.mp4"]
    with pytest.raises(ValueError):
        write_video(tmp_path / "empty.mp4", [])
    assert not (tmp_path / "empty.mp4").exists()


# -- the CLI end to end -------------------------------------------------------------------
def _eval_args(out: str, workers: int, *extra: str) -> list[str]:
    return ["eval", "--task", TASK, "--agent", "random", "--episodes", "2", "--seed", "0",
            "--out", out, "--workers", str(workers), "--max-steps", str(MAX_STEPS), *extra]


@pytest.fixture(scope="module")
def one_worker_run(tmp_path_factory) -> Path:
    cwd = tmp_path_factory.mktemp("eval1")
    sandbox_cli(*_eval_args("tmp", 1), cwd=cwd)
    return cwd / "tmp"


def test_cli_eval_writes_results_videos_table_and_plot(one_worker_run):
    out = one_worker_run
    results = json.loads((out / "results.json").read_text())
    meta = results["metadata"]
    assert meta["agent"] == "random" and meta["tasks"] == [TASK] and meta["base_seed"] == 0
    assert meta["gl_backend"] == sandbox.GL_BACKEND and meta["image_size"] == "default"
    assert meta["observation_sizes"] == {TASK: [180, 320]}  # LanguageTable's own camera size
    assert meta["framing"] is None and meta["framings"] == {TASK: "squash"}
    assert meta["agent_checkpoints"] == {TASK: None}          # the random agent has no weights
    assert meta["versions"]["mujoco"] and meta["versions"]["mink"] and meta["date"]
    assert meta["command"].startswith("sandbox eval --task lt-block4-b2b")
    episodes = results["per_episode"]
    assert [e["episode"] for e in episodes] == [0, 1]
    for e in episodes:
        assert e["task"] == TASK and e["seed"] == episode_seed(0, TASK, e["episode"])
        assert isinstance(e["instruction"], str) and e["instruction"]
        assert isinstance(e["success"], bool) and 1 <= e["steps"] <= MAX_STEPS
        name = f"{TASK}_{e['episode']}_{'success' if e['success'] else 'failure'}.mp4"
        assert e["video"] == name
        frames = decode(out / name)
        assert len(frames) in (e["steps"] + 1, e["steps"])
        assert frames[0].shape == (180, 320, 3)
    agg = results["per_task"][TASK]
    assert agg["episodes"] == 2 and agg["successes"] == sum(e["success"] for e in episodes)
    assert agg["wilson_95"] == list(wilson_interval(agg["successes"], 2))
    assert agg["mean_steps"] == pytest.approx(np.mean([e["steps"] for e in episodes]))
    table = (out / "results.md").read_text()
    assert f"| {TASK} | 2 | {agg['successes']} |" in table and "Wilson" in table
    failed = [e for e in episodes if not e["success"]]
    assert agg["failures_goal_distance"] == failures_goal_distance(episodes)
    if failed:
        near = agg["failures_goal_distance"]
        assert near["episodes"] == len(failed)
        assert (f"{TASK} {100 * near['median_start_m']:.1f} / {100 * near['median_closest_m']:.1f}"
                f" / {100 * near['median_final_m']:.1f} cm") in table
    assert f"- observations: {TASK} 180x320" in table
    png = (out / "success.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 1000
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == [LOCK_NAME]  # no temp


def test_plot_distances_reads_the_runs_goal_distances(one_worker_run, tmp_path):
    episodes = json.loads((one_worker_run / "results.json").read_text())["per_episode"]
    closest, final, succeeded = read_distances(one_worker_run)
    assert closest.tolist() == [e["closest_goal_distance"] for e in episodes]
    assert final.tolist() == [e["goal_distance"] for e in episodes]
    assert succeeded == sum(e["success"] for e in episodes) and (closest <= final).all()
    sandbox_cli("plot-distances", f"random={one_worker_run}", f"again={one_worker_run}",
                "--threshold", "0.05", "--out", "d/p.png", cwd=tmp_path)
    png = (tmp_path / "d" / "p.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 1000
    for runs, message in ([f"x={tmp_path}"], "no results.json"), (["nolabel"], "LABEL=FOLDER"):
        proc = sandbox_cli("plot-distances", *runs, "--out", "e.png", cwd=tmp_path, check=False)
        assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr
    proc = sandbox_cli("plot-distances", f"r={one_worker_run}", "--task", "lt-block8-b2b",
                       "--out", "e.png", cwd=tmp_path, check=False)
    assert proc.returncode == 2 and f"its tasks: {TASK}" in proc.stderr
    assert not (tmp_path / "e.png").exists()


def test_cli_two_workers_match_one(one_worker_run, tmp_path):
    sandbox_cli(*_eval_args("tmp", 2), cwd=tmp_path)
    one = json.loads((one_worker_run / "results.json").read_text())
    two = json.loads((tmp_path / "tmp" / "results.json").read_text())
    assert two["metadata"]["workers"] == 2
    assert two["per_episode"] == one["per_episode"]
    for e in one["per_episode"]:  # the same pictures, too
        a = decode(one_worker_run / e["video"])
        b = decode(tmp_path / "tmp" / e["video"])
        assert len(a) == len(b)
        # The rendered frames are bit-identical (test_rendered_frames_do_not_depend_on_history);
        # libx264's bytes were seen to vary for the second video a process encodes, by a few
        # levels at a few pixels, so compare the decoded pictures loosely.
        for x, y in zip(a, b):
            diff = np.abs(x.astype(int) - y.astype(int))
            assert diff.mean() < 0.5  # measured: ~0.0002 (a few pixels)


def test_cli_no_video_and_image_size(tmp_path):
    sandbox_cli("eval", "--task", TASK, "--agent", "random", "--episodes", "1", "--out", "o",
                "--max-steps", "3", "--no-video", "--image-size", "none", "--no-progress",
                cwd=tmp_path)
    out = tmp_path / "o"
    assert not list(out.glob("*.mp4"))
    results = json.loads((out / "results.json").read_text())
    assert results["metadata"]["image_size"] is None and results["per_episode"][0]["video"] is None


@pytest.mark.parametrize("args, message", [
    (["--task", "lt-nope"], "valid tasks: "),
    (["--task", f"{TASK},lt-nope"], "unknown task 'lt-nope'"),
    (["--task", TASK, "--agent", "nope"], "valid agents: "),
    (["--task", TASK, "--episodes", "0"], "--episodes: must be positive"),
    (["--task", TASK, "--workers", "0"], "--workers: must be positive"),
    (["--task", TASK, "--image-size", "180by320"], "expected HxW"),
])
def test_cli_bad_input_exits_2_without_traceback(tmp_path, args, message):
    proc = sandbox_cli("eval", *args, "--out", "o", cwd=tmp_path, check=False)
    assert proc.returncode == 2
    assert message in proc.stderr and "Traceback" not in proc.stderr
    if "valid tasks" in message:
        assert TASK in proc.stderr and "lt-block8-b2bR" in proc.stderr
    assert not (tmp_path / "o").exists()


def test_cli_list(tmp_path):
    proc = sandbox_cli("list", cwd=tmp_path)
    assert TASK in proc.stdout and "lt-nchoosek-test-b2b" in proc.stdout
    assert "random" in proc.stdout and "oracle" in proc.stdout


@pytest.mark.skipif(not HAS_ORACLE, reason="tasks/language_table/oracle.py not written yet")
def test_cli_oracle_succeeds_and_workers_agree(tmp_path):
    args = ["eval", "--task", TASK, "--episodes", "2", "--seed", "1", "--max-steps", "80"]
    sandbox_cli(*args, "--out", "one", "--workers", "1", cwd=tmp_path)
    sandbox_cli(*args, "--out", "two", "--workers", "2", "--no-video", cwd=tmp_path)
    one = json.loads((tmp_path / "one" / "results.json").read_text())
    two = json.loads((tmp_path / "two" / "results.json").read_text())
    assert one["metadata"]["agent"] == "oracle"
    assert any(e["success"] for e in one["per_episode"])
    for e in one["per_episode"]:
        assert (tmp_path / "one" / e["video"]).exists()
        if e["success"]:
            assert e["video"].endswith("_success.mp4") and e["steps"] < 80
            assert len(decode(tmp_path / "one" / e["video"])) == e["steps"] + 1
            assert e["goal_distance"] < 0.05          # block2block's threshold
        assert e["closest_goal_distance"] <= min(e["goal_distance"], e["start_goal_distance"])
    strip = (lambda entries: [{k: v for k, v in e.items() if k != "video"} for e in entries])
    assert strip(one["per_episode"]) == strip(two["per_episode"])


def _pool_workers(parent: int) -> list[int]:
    """Live spawned pool workers whose parent is ``parent`` (read from /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmd = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        state, ppid = stat.rsplit(")", 1)[1].split()[:2]
        if int(ppid) == parent and state != "Z" and b"multiprocessing-fork" in cmd:
            found.append(int(entry.name))
    return found


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize("command, written", [
    (["eval", "--agent", "random", "--no-video"], "results.md.partial"),
    (["generate", "--image-size", "32"], "meta/info.json")])
def test_sigterm_stops_the_worker_pool_with_the_run(command, written, tmp_path):
    """An eval or a dataset run stopped with SIGTERM (``kill``, a job scheduler) takes its
    workers with it before it exits (without this they ran on to the end of their episode or
    shard), and leaves no half-written results: an eval writes the finished episodes' results,
    marked partial (tests/sandbox/test_eval_reliability.py), a dataset no info.json."""
    import signal
    import time

    proc = subprocess.Popen([sys.executable, "-m", "sandbox", *command, "--task", TASK,
                             "--episodes", "200", "--workers", "2", "--out", "out"],
                            cwd=tmp_path, env=ENV, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 180
        while len(workers := _pool_workers(proc.pid)) < 2:
            assert proc.poll() is None and time.monotonic() < deadline, "no workers started"
            time.sleep(0.2)
        time.sleep(3)                                   # let them get into their episodes
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=60) == 128 + signal.SIGTERM
        alive = [w for w in workers if Path(f"/proc/{w}").exists()
                 and not (Path(f"/proc/{w}/stat").read_text().rsplit(")", 1)[1].split()[0]
                          == "Z")]
        assert alive == [], f"workers {alive} outlived the run"
        if written.endswith(".partial"):
            meta = json.loads((tmp_path / "out" / "results.json").read_text())["metadata"]
            assert meta["partial"] is True and meta["missing_episodes"]
        else:
            assert not (tmp_path / "out" / written).exists()
    finally:
        proc.kill()


def test_rendered_frames_do_not_depend_on_history():
    """The frames a video is made of: bit-identical for a fresh env and a reused one."""
    config = EvalConfig(tasks=(TASK,), out=Path("unused"), agent="random", episodes=2,
                        max_steps=MAX_STEPS)
    specs = plan_episodes(config)

    def frames(runner, spec):
        env = runner.env(spec.task)
        agent = make_agent(spec.agent, get_task(spec.task), env, spec.agent_seed)
        return run_episode(spec, env, agent, record_video=True).frames

    reused = EpisodeRunner(config)
    frames(reused, specs[0])
    after_history = frames(reused, specs[1])
    fresh = frames(EpisodeRunner(config), specs[1])
    assert len(after_history) == len(fresh) == MAX_STEPS + 1
    for x, y in zip(after_history, fresh):
        np.testing.assert_array_equal(x, y)
