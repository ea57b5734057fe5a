"""Batch evaluation: tasks x episodes, in one process, a pool of spawned workers, or Ray actors
on a cluster (``sandbox.evaluate_ray``).

Every episode is an ``EpisodeSpec`` whose seed is derived from (base seed, task, episode index)
alone, and each episode builds its agent afresh from that seed, so results do not depend on how
many workers ran or which episodes a worker ran before: one process and N give the same
``per_episode`` entries. Workers are started with ``spawn`` and each builds its own envs and
renderers; ``LP_NUM_THREADS=1`` is in their environment from the start, so Mesa's llvmpipe
does not oversubscribe the cores. Each process runs episodes with a
``sandbox.episode_runner.EpisodeRunner``; the request is an ``sandbox.eval_config.EvalConfig``.

Outputs in the ``out`` folder, each written under a temporary name and renamed:
``results.json`` (``metadata``, ``per_episode``, ``per_task``, ``aggregated``),
``results.md`` (a per-task table), ``success.png`` (success rates with Wilson intervals) and
``{task}_{episode}_{success|failure}.mp4`` per episode unless video is off.

One run writes into a folder at a time (``sandbox.output_lock``); the folder is checked to be
writable before the first episode. A run stopped by Ctrl-C or SIGTERM writes the finished
episodes' results, marked ``metadata.partial`` with the ``missing_episodes``, and
``EvalConfig.resume`` continues it: the episodes already in ``results.json`` (same task,
episode and seed, same run settings) are kept and only the missing ones run, so the final
results are those of one uninterrupted run.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import hashlib
import json
import multiprocessing as mp
import multiprocessing.util
import os
import platform
import re
import shlex
import signal
import sys
import threading
import time
from dataclasses import replace
from importlib import metadata as _metadata
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np
from tqdm import tqdm

import sandbox
from sandbox.atomic import figure_png, write_text_atomic
from sandbox.episode import EpisodeSpec
from sandbox.episode_runner import EpisodeError, EpisodeRunner, ask_agent
from sandbox.eval_config import TASK_DEFAULT, EvalConfig, EvalConfigError, check_config
from sandbox.evaluate_ray import iter_results_ray
from sandbox.output_lock import output_lock
from sandbox.registry import (agent_observation_size,
                              agent_provenance, get_task)
from sandbox.robustness import robustness, robustness_markdown, write_robustness_plot
from sandbox.step_reports import QueueReport, StepSink, Throttle, relay
from sandbox.suites import get_suite
from sandbox.video import CODEC, PIX_FMT
from sandbox.wilson import wilson_interval

WORKER_ENV = {"LP_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
"""Set in spawned workers' environment (unless already set): one llvmpipe / OpenMP thread."""

SEED_DERIVATION = (
    "numpy SeedSequence([base_seed, *sha256(task)[:8] as 2 little-endian uint32, episode])"
    ".generate_state(1, uint32)[0], unless the task has its own scheme (TaskSpec.episode_seed, "
    "e.g. CLIPort's train 2i / val 2i+1 / test 10001+2i with i = base_seed + episode)"
)
VERSIONED_PACKAGES = ("mujoco", "mink", "numpy", "gymnasium", "av", "slotdit-sandbox")


# -- planning -------------------------------------------------------------------------------
def episode_seed(base_seed: int, task: str, episode: int) -> int:
    """The seed of episode ``episode`` of ``task`` in a run with ``base_seed`` (a uint32)."""
    if base_seed < 0 or episode < 0:
        raise EvalConfigError(f"seeds and episode indices must be non-negative, got "
                              f"base_seed={base_seed}, episode={episode}")
    digest = hashlib.sha256(task.encode("utf-8")).digest()[:8]
    words = np.frombuffer(digest, dtype="<u4").tolist()
    seq = np.random.SeedSequence([int(base_seed), *words, int(episode)])
    return int(seq.generate_state(1, np.uint32)[0])


def task_episode_seed(base_seed: int, task: str, episode: int) -> int:
    """The task's own seed scheme if it has one, else ``episode_seed``."""
    spec = get_task(task)
    if spec.episode_seed is None:   # a perturbed task is seeded as its unperturbed base
        return episode_seed(base_seed, spec.base or task, episode)
    scheme = spec.episode_seed
    return int(scheme(base_seed, episode))


def plan_episodes(config: EvalConfig) -> list[EpisodeSpec]:
    """Episodes 0..N-1 of every task, in task order."""
    return [
        EpisodeSpec(task=task, agent=config.agent, seed=task_episode_seed(config.seed, task, ep),
                    max_steps=config.max_steps, episode=ep)
        for task in config.tasks for ep in range(config.episodes)
    ]


def parse_tasks(text: str | Sequence[str]) -> tuple[str, ...]:
    """Comma-separated task names (or a list), stripped, duplicates dropped, order kept."""
    items = text.split(",") if isinstance(text, str) else list(text)
    names = [t.strip() for t in items if t.strip()]
    return tuple(dict.fromkeys(names))


def unbuildable_tasks(config: EvalConfig) -> dict[str, str]:
    """Tasks the agent says it cannot run (e.g. no checkpoint for that environment), with the
    reason; a suite reports them as not run instead of stopping the whole grid."""
    out = {}
    for task in config.tasks:
        try:
            agent_observation_size(config.agent, task)
        except Exception as e:  # the agent's own error says what is missing
            out[task] = f"{type(e).__name__}: {e}"
    return out


def check_agent_loads(config: EvalConfig, tasks: Sequence[str]) -> dict[str, Any]:
    """Ask the agent what it loads on each task (``AgentFactory.provenance``) before any episode
    runs: a factory that verifies its checkpoints there (e.g. damaged weights) stops the run
    with ``AgentBuildError`` naming the file, before any episode or result is written. Returns
    task -> that record, for the run's metadata (``agent_checkpoints``)."""
    return {task: ask_agent(agent_provenance, config.agent, task) for task in tasks}


def suite_reference(config: EvalConfig) -> dict[str, Any]:
    suite = get_suite(config.suite)
    return {"suite": suite.name, "source": suite.reference_source,
            "paper_pc_success": suite.reference.get(config.agent, {})}


_RUNNER: EpisodeRunner | None = None


def _init_worker(config: EvalConfig, queue=None, every: float = 0.0) -> None:
    global _RUNNER
    on_step = None if queue is None else Throttle(QueueReport(queue), every)
    _RUNNER = EpisodeRunner(config, on_step)
    multiprocessing.util.Finalize(_RUNNER, _RUNNER.close, exitpriority=10)


def _run_in_worker(spec: EpisodeSpec) -> dict[str, Any]:
    assert _RUNNER is not None, "worker not initialised"
    return _RUNNER(spec)


@contextlib.contextmanager
def worker_environ(values: dict[str, str] = WORKER_ENV) -> Iterator[None]:
    """Add ``values`` to os.environ (keeping any the user set) for the block's duration."""
    added = {k: v for k, v in values.items() if k not in os.environ}
    os.environ.update(added)
    try:
        yield
    finally:
        for k in added:
            os.environ.pop(k, None)


@contextlib.contextmanager
def _relay(ctx, on_step: StepSink | None) -> Iterator[Any]:
    """A queue the workers report steps into, passed on to ``on_step`` while the block runs
    (None, and nothing passed on, without ``on_step``)."""
    if on_step is None:
        yield None
        return
    queue = ctx.Queue()
    try:
        with relay(queue, on_step):
            yield queue
    finally:
        queue.close()


def _iter_results(config: EvalConfig, specs: list[EpisodeSpec],
                  on_step: StepSink | None = None,
                  every: float = 0.0) -> Iterator[dict[str, Any]]:
    """Each episode's result as it finishes; ``on_step`` hears the running episodes' steps
    (each worker's reports at most one every ``every`` seconds after an episode's first)."""
    workers = min(config.workers, len(specs))
    if workers == 0:                    # e.g. a resumed run that had finished
        return
    if config.ray is not None:
        yield from iter_results_ray(config, specs, on_step, every)
        return
    if workers == 1:
        report = None if on_step is None else Throttle(
            lambda spec, steps: on_step(spec.task, spec.episode, steps), every)
        runner = EpisodeRunner(config, report)
        try:
            for spec in specs:
                yield runner(spec)
        finally:
            runner.close()
        return
    ctx = mp.get_context("spawn")
    # Children inherit the environment from their first instruction, before any import; it
    # stays set while the pool lives, in case the pool replaces a worker.
    with worker_environ(WORKER_ENV), terminate_raises(), _relay(ctx, on_step) as queue:
        pool = ctx.Pool(workers, initializer=_init_worker, initargs=(config, queue, every))
        try:
            yield from pool.imap_unordered(_run_in_worker, specs, chunksize=1)
            pool.close()
            pool.join()
        finally:
            pool.terminate()


@contextlib.contextmanager
def terminate_raises() -> Iterator[None]:
    """While the block runs (in the main thread), SIGTERM exits through ``SystemExit`` rather
    than killing the process outright, so ``finally`` blocks run and the worker pool is
    terminated with it instead of running on."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def _exit(signum, frame):
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, _exit)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


class LiveBar:
    """The progress bar: episodes done and their successes, and in its postfix the running
    episodes' steps (``running=ep3:17``, episode:steps, one per worker), redrawn as reports
    come in (from the episode loop here or, through a queue, from the workers)."""

    def __init__(self, bar) -> None:
        self.bar = bar
        self.running: dict[tuple[str, int], int] = {}
        self.finished: set[tuple[str, int]] = set()
        self.successes = self.done = 0
        self._lock = threading.Lock()

    def step(self, task: str, episode: int, steps: int) -> None:
        with self._lock:
            if (task, episode) not in self.finished:   # a report may trail the result
                self.running[(task, episode)] = steps
                self._show(refresh=True)

    def episode_done(self, entry: dict[str, Any]) -> None:
        with self._lock:
            key = (entry["task"], entry["episode"])
            self.finished.add(key)
            self.running.pop(key, None)
            self.successes += bool(entry["success"])
            self.done += 1
            self._show(refresh=False)
            self.bar.update(1)

    def _show(self, refresh: bool) -> None:
        postfix = {"success": f"{self.successes}/{self.done}"}
        if self.running:
            running = sorted(self.running.items())
            postfix["running"] = " ".join(f"ep{e}:{n}" for (_, e), n in running)
        self.bar.set_postfix(postfix, refresh=refresh)


def run_with_progress(config: EvalConfig, specs: list[EpisodeSpec],
                      done: list[dict[str, Any]]) -> None:
    """Run ``specs``, appending each episode's result to ``done`` as it finishes (so an
    interrupted run keeps the finished ones), under a progress bar unless ``config.progress``
    is off."""
    # Redraw at most every 5 s when stderr is a log file rather than a terminal.
    tty = sys.stderr.isatty()
    interval = 0.1 if tty else 5.0
    with tqdm(total=len(specs), unit="ep", desc=f"eval {config.agent}", dynamic_ncols=True,
              disable=not config.progress, mininterval=interval) as bar:
        live = LiveBar(bar)
        on_step = live.step if config.progress else None
        # closed here, also when interrupted: the workers stop before the results are written
        with contextlib.closing(_iter_results(config, specs, on_step,
                                              every=0.5 if tty else interval)) as results:
            for item in results:
                done.append(item)
                live.episode_done(item["entry"])


def check_writable(out: Path) -> None:
    """Create ``out`` and write and remove a probe file in it, so that a run that cannot save
    its results is refused before its first episode, naming the folder."""
    if out.exists() and not out.is_dir():
        raise EvalConfigError(f"output folder {out} is a file; --out names a folder (created "
                              f"if needed)")
    probe = out / f".write-probe.{os.getpid()}"
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise EvalConfigError(f"cannot write into output folder {out}: "
                              f"{e.strerror or type(e).__name__}; choose a writable --out") from e


def remove_debris(out: Path) -> None:
    """Temporary files a killed run left (a worker stopped while it wrote a video): the caller
    holds the folder's lock, so no run is writing them."""
    for path in [*out.glob(".*.tmp"), *out.glob(".*.tmp.*")]:
        path.unlink(missing_ok=True)


def evaluate(config: EvalConfig) -> dict[str, Any]:
    """Run every episode of ``config`` (with ``resume``, those not yet in
    ``out/results.json``), write the outputs into ``config.out``, return the results (the
    content of ``results.json``). Ctrl-C or SIGTERM: the finished episodes' results are
    written, marked partial, and the interruption goes on (KeyboardInterrupt, SystemExit)."""
    check_config(config)
    out = Path(config.out)
    check_writable(out)
    with output_lock(out):
        remove_debris(out)
        not_run = unbuildable_tasks(config) if config.suite else {}
        runnable = tuple(t for t in config.tasks if t not in not_run)
        checkpoints = check_agent_loads(config, runnable)
        specs = plan_episodes(replace(config, tasks=runnable))
        previous = previous_results(config, out)
        done = kept_episodes(previous, specs, out, config.video)
        kept = {(d["entry"]["task"], d["entry"]["episode"]) for d in done}
        todo = [s for s in specs if (s.task, s.episode) not in kept]
        date = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        start = time.perf_counter()
        stopped: BaseException | None = None
        try:
            with terminate_raises():
                run_with_progress(config, todo, done)
        except (KeyboardInterrupt, SystemExit, EpisodeError) as e:  # keep what finished
            stopped = e
        eval_s = time.perf_counter() - start
        if previous and kept:              # the earlier run's time, too
            eval_s += float(previous["metadata"].get("eval_s") or 0.0)
        results = assemble_results(config, specs, done, not_run, runnable, date, eval_s,
                                   checkpoints)
        results["metadata"]["resumed_episodes"] = len(kept)
        write_outputs(out, results)
    if stopped is not None:
        why = "stopped by an error" if isinstance(stopped, EpisodeError) else "interrupted"
        print(f"\n{why}: {len(done)} of {len(specs)} episodes finished; their results are "
              f"in {out / 'results.json'} (partial); run the same command with --resume to "
              f"run the others", file=sys.stderr)
        raise stopped
    return results


def assemble_results(config: EvalConfig, specs: list[EpisodeSpec], done: list[dict[str, Any]],
                     not_run: dict[str, str], runnable: tuple[str, ...], date: str,
                     eval_s: float, checkpoints: dict[str, Any]) -> dict[str, Any]:
    """The content of ``results.json`` from the finished episodes' results; ``metadata``
    says whether any of ``specs`` is missing (``partial``) and which."""
    order = {task: i for i, task in enumerate(config.tasks)}
    done.sort(key=lambda d: (order[d["entry"]["task"]], d["entry"]["episode"]))
    per_episode = [d["entry"] for d in done]
    walls = [d["wall_s"] for d in done]
    per_task = {
        task: aggregate([e for e in per_episode if e["task"] == task],
                        [w for e, w in zip(per_episode, walls) if e["task"] == task])
        for task in config.tasks
    }
    for task, reason in not_run.items():
        per_task[task]["not_run"] = reason
    overall = aggregate(per_episode, walls)
    overall["eval_s"] = eval_s
    stages = sorted({k for d in done for k in d.get("agent_s", {})})
    if stages:  # where the agent's time went (encode / sample / idm ...), summed over episodes
        overall["agent_seconds"] = {k: float(sum(d["agent_s"].get(k, 0.0) for d in done))
                                    for k in stages}
    finished = {(e["task"], e["episode"]) for e in per_episode}
    missing = [{"task": s.task, "episode": s.episode, "seed": s.seed} for s in specs
               if (s.task, s.episode) not in finished]
    metadata = run_metadata(config, date, eval_s, done, runnable, checkpoints)
    metadata.update(partial=bool(missing), missing_episodes=missing)
    results = {
        "metadata": metadata,
        "per_episode": per_episode,
        "per_task": per_task,
        "aggregated": overall,
        # what a resumed run needs of the kept episodes beside their entries
        "timings": [{"task": d["entry"]["task"], "episode": d["entry"]["episode"],
                     "wall_s": d["wall_s"], "agent_s": d.get("agent_s", {})} for d in done],
    }
    if config.suite:
        results["reference"] = suite_reference(config)
    return results


def write_outputs(out: Path, results: dict[str, Any]) -> None:
    """results.json, results.md and success.png, each atomically; with perturbed tasks also
    the robustness table and plot (``sandbox.robustness``)."""
    report = robustness(results)
    if report is not None:
        results["robustness"] = report
    write_json(out / "results.json", results)
    write_text(out / "results.md", results_markdown(results))
    write_success_plot(out / "success.png", results)
    if report is not None:
        write_text(out / "robustness.md", robustness_markdown(results))
        write_robustness_plot(out / "robustness.png", results)


# -- resuming -------------------------------------------------------------------------------
def run_settings(config: EvalConfig) -> dict[str, Any]:
    """What decides a run's per-episode results, as JSON-ready data: a resumed run must have
    the same (the worker count and the progress bar do not count)."""
    size = config.image_size
    return {"tasks": list(config.tasks), "agent": config.agent,
            "agent_options": [list(p) for p in config.agent_options],
            "episodes": config.episodes, "seed": config.seed, "max_steps": config.max_steps,
            "image_size": size if size in (None, TASK_DEFAULT) else list(size),
            "framing": config.framing, "video": config.video, "caption": config.caption,
            "agent_threads": config.agent_threads, "suite": config.suite}


def previous_results(config: EvalConfig, out: Path) -> dict[str, Any] | None:
    """The results already in ``out`` that ``config.resume`` continues (None when there are
    none, or without resume). A partial run is refused without resume (it would be lost), and
    with resume one of other settings; a complete run is overwritten without resume."""
    path = out / "results.json"
    if not path.exists():
        return None
    try:
        previous = json.loads(path.read_text())
        meta = previous["metadata"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        if not config.resume:
            return None       # not a run's results: overwritten, as before
        raise EvalConfigError(f"--resume: {path} cannot be read ({e}); choose another --out "
                              f"or remove it") from e
    if not config.resume:
        if meta.get("partial"):
            raise EvalConfigError(
                f"{out} holds an interrupted run ({len(previous.get('per_episode', []))} "
                f"episodes done, {len(meta.get('missing_episodes', []))} missing): continue it "
                f"with --resume and the same arguments, or choose another --out")
        return None
    check_same_settings(meta, config, path)
    return previous


def check_same_settings(meta: dict[str, Any], config: EvalConfig, path: Path) -> None:
    """Refuse to resume the run of ``path`` with other settings, naming each that differs."""
    before = meta.get("run_settings")
    if before is None:
        raise EvalConfigError(f"--resume: {path} records no run settings (written before "
                              f"runs could be resumed); choose another --out")
    now = json.loads(json.dumps(run_settings(config)))
    differ = [f"{k} {before.get(k)!r} (now {v!r})" for k, v in now.items()
              if before.get(k) != v]
    if differ:
        raise EvalConfigError(f"--resume: the run in {path.parent} was made with other "
                              f"settings: {'; '.join(differ)}; resume with the same arguments "
                              f"or choose another --out")


def kept_episodes(previous: dict[str, Any] | None, specs: list[EpisodeSpec], out: Path,
                  video: bool) -> list[dict[str, Any]]:
    """The episodes of ``previous`` that ``specs`` plan (same task, episode and seed), with
    their video where the run writes videos, as results of this run."""
    if previous is None:
        return []
    meta = previous["metadata"]
    planned = {(s.task, s.episode): s.seed for s in specs}
    timings = {(t["task"], t["episode"]): t for t in previous.get("timings", [])}
    kept = []
    for entry in previous.get("per_episode", []):
        key = (entry["task"], entry["episode"])
        if planned.get(key) != entry["seed"]:
            continue
        if video and not (entry.get("video") and (out / entry["video"]).is_file()):
            continue                                   # its video is gone: run it again
        timing = timings.get(key, {})
        task = entry["task"]
        kept.append({"entry": entry, "wall_s": timing.get("wall_s", float("nan")),
                     "agent_s": timing.get("agent_s", {}),
                     "image_size": (meta.get("observation_sizes") or {}).get(task),
                     "framing": (meta.get("framings") or {}).get(task),
                     "agent_settings": (meta.get("agent_settings") or {}).get(task)})
    return kept


# -- reporting --------------------------------------------------------------------------------
def aggregate(entries: list[dict[str, Any]], walls: list[float]) -> dict[str, Any]:
    n = len(entries)
    k = sum(bool(e["success"]) for e in entries)
    low, high = wilson_interval(k, n)
    mean = (lambda xs: float(np.mean(xs)) if n else float("nan"))
    return {
        "episodes": n,
        "successes": k,
        "success_rate": k / n if n else float("nan"),
        "pc_success": 100.0 * k / n if n else float("nan"),
        "wilson_95": [low, high],
        "mean_steps": mean([e["steps"] for e in entries]),
        "avg_sum_reward": mean([e["sum_reward"] for e in entries]),
        "avg_max_reward": mean([e["max_reward"] for e in entries]),
        "eval_ep_s": mean(walls),
        "failures_goal_distance": failures_goal_distance(entries),
    }


def failures_goal_distance(entries: list[dict[str, Any]]) -> dict[str, Any] | None:
    """How near the failed episodes came: the median of their ``goal_distance`` at the start,
    at their closest and at the end (m), or None where no failure recorded one (all
    succeeded, or a task without a goal distance)."""
    failed = [e for e in entries if not e["success"] and e.get("goal_distance") is not None]
    if not failed:
        return None
    return {"episodes": len(failed),
            "median_start_m": float(np.median([e["start_goal_distance"] for e in failed])),
            "median_final_m": float(np.median([e["goal_distance"] for e in failed])),
            "median_closest_m": float(np.median([e["closest_goal_distance"] for e in failed]))}


def _version(package: str) -> str | None:
    try:
        return _metadata.version(package)
    except _metadata.PackageNotFoundError:
        return None


def run_metadata(config: EvalConfig, date: str, eval_s: float, done: list[dict[str, Any]],
                 runnable: tuple[str, ...], checkpoints: dict[str, Any]) -> dict[str, Any]:
    argv = list(config.argv) if config.argv is not None else None
    return {
        "command": shlex.join(["sandbox", *argv]) if argv is not None else None,
        "argv": argv,
        "agent": config.agent,
        "agent_options": dict(config.agent_options),
        "suite": config.suite,
        "tasks": list(config.tasks),
        "episodes_per_task": config.episodes,
        "base_seed": config.seed,
        "seed_derivation": SEED_DERIVATION,
        "agent_seed_derivation": "SeedSequence([seed, 1]).generate_state(1, uint32)[0]",
        "max_steps": config.max_steps,
        "image_size": (config.image_size if config.image_size in (None, TASK_DEFAULT)
                       else list(config.image_size)),
        "framing": config.framing,
        "video": ({"fps": "task's frame rate (LanguageTable 10, CLIPort 20)", "codec": CODEC,
                   "pix_fmt": PIX_FMT, "caption": config.caption} if config.video else None),
        "workers": min(config.workers, len(config.tasks) * config.episodes),
        "ray": None if config.ray is None else {**config.ray_resources().record(),
                                                 "max_actors": config.ray_actors},
        "agent_threads": config.agent_threads,
        "run_settings": run_settings(config),
        "gl_backend": sandbox.GL_BACKEND,
        "date": date,
        "eval_s": eval_s,
        "versions": {"python": platform.python_version(),
                     **{p: _version(p) for p in VERSIONED_PACKAGES}},
        "platform": platform.platform(),
        # what the observations really were, after any agent's own choice
        "observation_sizes": {d["entry"]["task"]: d.get("image_size") for d in done},
        "framings": {d["entry"]["task"]: d.get("framing") for d in done},
        # the agent's options with its defaults resolved (None for agents that do not say)
        "agent_settings": {d["entry"]["task"]: d.get("agent_settings") for d in done},
        # which weights the agent ran with (None for agents without checkpoints)
        "agent_checkpoints": {t: checkpoints[t] for t in runnable},
        # the perturbation factors and levels of perturbed tasks (sandbox.perturb)
        "perturbations": {t: dict(get_task(t).perturb) for t in config.tasks
                          if get_task(t).perturb},
    }


def _size_text(size: Any) -> str:
    """``default``, ``180x320`` or ``none``."""
    if isinstance(size, str):
        return size
    return "x".join(map(str, size)) if size else "none"


def _pct(x: float) -> str:
    return f"{100.0 * x:.1f}%"


def _without_split(task: str) -> str:
    """``cliport-seen-train`` -> ``cliport-seen``: a split's seeds are the same task."""
    return re.sub(r"-(train|val|test)$", "", task)


def trained_elsewhere(meta: dict[str, Any]) -> dict[str, str]:
    """Tasks the agent ran on with checkpoints trained for other tasks (another split of the
    same task is the same task): task -> those tasks (from each checkpoint's recorded task;
    agents without checkpoints have none)."""
    out = {}
    for task, roles in (meta.get("agent_checkpoints") or {}).items():
        trained = sorted({r["task"] for r in (roles or {}).values() if r.get("task")})
        if any(_without_split(t) != _without_split(task) for t in trained):
            out[task] = ", ".join(trained)
    return out


def results_markdown(results: dict[str, Any]) -> str:
    meta = results["metadata"]
    size = meta["image_size"]
    lines = [
        f"# Evaluation: agent `{meta['agent']}`",
        "",
        f"- tasks: {len(meta['tasks'])}, episodes per task: {meta['episodes_per_task']}, "
        f"base seed: {meta['base_seed']}, max steps: {meta['max_steps']}",
        f"- image size: {_size_text(size)}, "
        f"GL backend: {meta['gl_backend']}, workers: {meta['workers']}",
        f"- date: {meta['date']}, wall time: {meta['eval_s']:.1f} s, versions: "
        + ", ".join(f"{k} {v}" for k, v in meta["versions"].items() if v),
    ]
    sizes = meta.get("observation_sizes") or {}
    framings = meta.get("framings") or {}
    if size == TASK_DEFAULT and sizes:      # the agent may have chosen its camera size
        lines.append("- observations: " + ", ".join(
            f"{t} {'x'.join(map(str, s)) if s else 'no image'}"
            + (" (crop framing)" if s and framings.get(t) == "crop" else "")
            for t, s in sizes.items()))
    settings: dict[str, list[str]] = {}              # one line per distinct setting
    for t, v in (meta.get("agent_settings") or {}).items():
        if v:
            settings.setdefault(", ".join(f"{k}={x}" for k, x in v.items()), []).append(t)
    for text, tasks in settings.items():
        lines.append(f"- agent settings ({', '.join(tasks)}): {text}")
    if meta["command"]:
        lines.append(f"- command: `{meta['command']}`")
    if meta.get("partial"):
        lines.append(f"- **partial**: interrupted with {len(meta['missing_episodes'])} episodes "
                     f"not run; run the same command with `--resume` to run them")
    ref = results.get("reference")
    paper = ref["paper_pc_success"] if ref else None
    if ref:
        lines.append(f"- suite: `{ref['suite']}`; paper figures: {ref['source']}"
                     + ("" if paper else f" (none for agent `{meta['agent']}`)"))
    head = "| task | episodes | successes | success rate | 95% Wilson interval | mean steps |"
    rule = "|---|---:|---:|---:|---:|---:|"
    if ref:
        head, rule = head + " paper |", rule + "---:|"
    lines += ["", head, rule]
    rows = list(results["per_task"].items())
    if len(rows) > 1:
        rows.append(("**all**", results["aggregated"]))
    elsewhere = trained_elsewhere(meta)
    for name, agg in rows:
        extra = ""
        if ref:
            extra = (f" {paper[name]:.1f}% |" if paper and name in paper else " — |")
        shown = f"{name} \\*" if name in elsewhere else name
        if agg.get("not_run"):
            lines.append(f"| {shown} | 0 | — | not run: {agg['not_run']} | — | — |{extra}")
            continue
        low, high = agg["wilson_95"]
        lines.append(
            f"| {shown} | {agg['episodes']} | {agg['successes']} | {_pct(agg['success_rate'])} "
            f"| {_pct(low)} – {_pct(high)} | {agg['mean_steps']:.1f} |{extra}"
        )
    if elsewhere:
        lines += ["", "\\* zero-shot: the agent's checkpoints were trained on "
                  f"{', '.join(sorted(set(elsewhere.values())))}, not on the tasks marked so"]
    near = [(name, agg["failures_goal_distance"]) for name, agg in results["per_task"].items()
            if agg.get("failures_goal_distance")]
    if near:
        lines += ["", "Failed episodes' distance from the goal (`goal_distance`, what the success "
                  "threshold applies to), median at the start / at their closest / at the end: "
                  + ", ".join(f"{name} {100 * d['median_start_m']:.1f} / "
                              f"{100 * d['median_closest_m']:.1f} / "
                              f"{100 * d['median_final_m']:.1f} cm ({d['episodes']} failed)"
                              for name, d in near)]
    seconds = results["aggregated"].get("agent_seconds")
    if seconds:
        total = sum(seconds.values()) or 1.0
        lines += ["", "Agent time: " + ", ".join(
            f"{k} {v:.1f} s ({100 * v / total:.0f}%)" for k, v in seconds.items())]
    return "\n".join(lines) + "\n"


def write_success_plot(path: Path, results: dict[str, Any]) -> Path:
    names = [n for n, a in results["per_task"].items()
             if not a.get("not_run") and a["episodes"]]   # an interrupted run may have none
    aggs = [results["per_task"][n] for n in names]
    paper = (results.get("reference") or {}).get("paper_pc_success") or {}
    rates = np.array([a["success_rate"] for a in aggs])
    lows = np.array([a["wilson_95"][0] for a in aggs])
    highs = np.array([a["wilson_95"][1] for a in aggs])
    x = np.arange(len(names))
    with figure_png(path, figsize=(max(4.0, 1.0 + 0.9 * len(names)), 4.0),
                    dpi=120) as (fig, ax):
        ax.bar(x, rates, color="tab:blue", alpha=0.8, width=0.6)
        ax.errorbar(x, rates, yerr=np.vstack([rates - lows, highs - rates]), fmt="none",
                    ecolor="black", capsize=4, linewidth=1)
        for xi, a in zip(x, aggs):
            ax.text(xi, min(a["wilson_95"][1] + 0.02, 1.04), f"{a['successes']}/{a['episodes']}",
                    ha="center", va="bottom", fontsize=8)
        marked = [(xi, paper[n] / 100.0) for xi, n in zip(x, names) if n in paper]
        if marked:
            ax.scatter(*zip(*marked), marker="_", s=400, color="tab:red", zorder=3,
                       label="paper")
            ax.legend(loc="upper right", fontsize=8)
        ax.set_xticks(x, names, rotation=30 if len(names) > 2 else 0, ha="right"
                      if len(names) > 2 else "center", fontsize=8)
        ax.set_ylim(0.0, 1.1)
        ax.set_ylabel("success rate (95% Wilson interval)")
        meta = results["metadata"]
        ax.set_title(f"agent {meta['agent']}, {meta['episodes_per_task']} episodes/task, "
                     f"seed {meta['base_seed']}", fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    return path


def write_text(path: Path, text: str) -> Path:
    return write_text_atomic(path, text)


def write_json(path: Path, data: Any) -> Path:
    return write_text(path, json.dumps(data, indent=2, allow_nan=True) + "\n")
