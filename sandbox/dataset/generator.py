"""Generate a dataset of successful oracle episodes: sharded, resumable, parallel, distributed.

The unit of work is a *shard*: attempts ``[s K, (s + 1) K)`` of a task, each attempt one seeded
episode (the task's own seed scheme, e.g. CLIPort's, or a hash of task, split and attempt), so
an attempt's seed depends on its index alone, never on the shard size or the worker count.
A shard keeps its successful episodes (failures are counted) and is written by one
``ShardWriter`` under a temporary name, its summary (``attempts.json``: the seeds kept and
failed) with it, then renamed: the rename commits the shard, complete and summarised. Killing
the generator at any moment loses at most the shards in flight; running the same command again
removes what the killed run left half-done (:func:`recover_staging`) and continues. Workers die
with the main process, so a killed run writes nothing after it.
The dataset is the first ``episodes`` kept episodes in shard order, so the same command gives
the same episodes however many workers ran and however often it was resumed. ``finalize``
then writes the LeRobot v3.0 layout (one data, extras and video file per shard used).

The shard size ``K`` is ``--shard-attempts`` where given, else it follows from the episode
count alone (:func:`shard_attempts_for`: small jobs get small shards, so that they too spread
over the workers); a dataset that is resumed or extended keeps the size it was started with.
Progress is reported per attempt: workers send each attempt's outcome through a queue.

Workers are processes started with "spawn" (each builds its own env and renderer, one
llvmpipe thread) or, with ``ray``, Ray tasks on a cluster (``sandbox.ray_cluster``: ``local``,
``auto`` or an address), writing into a folder every node sees; their progress also arrives per
attempt, and a shard whose worker died runs again. An attempt that raises stops the run with
``ShardError`` naming the shard, the attempt and its seed; the committed shards stay.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import dataclasses
import json
import math
import multiprocessing as mp
import os
import queue
import shutil
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
from tqdm import tqdm

from sandbox.atomic import remove_temporaries, write_text_atomic
from sandbox.dataset.finalize import finalize
from sandbox.dataset.format import EXTRAS_EPISODES_PATH, SHARD_ATTEMPTS
from sandbox.dataset.rollout import rollout
from sandbox.dataset.shard_writer import ShardWriter
from sandbox.dataset.staging import clean_staging, shard_name, staging_dir
from sandbox.faults import fault_point
from sandbox.evaluate import episode_seed, terminate_raises, worker_environ
from sandbox.output_lock import output_lock
from sandbox.ray_cluster import (DEFAULT_RETRIES, RayResources, capacity, connected,
                                 progress_queue)
from sandbox.registry import (NO_PREFERENCE, PERTURB_SEPARATOR, UnknownNameError, agent_names,
                              agent_observation_framing, agent_observation_size, get_task,
                              make_agent, tasks)
from sandbox.render import DEFAULT_FRAMING, LEGACY_FRAMING, check_framing_name

MAX_SHARD_ATTEMPTS = 25   # the automatic shard size for large jobs
PARALLEL_SHARDS = 16      # smaller jobs are cut into about this many shards

# report(shard, attempt, kept): one attempt's outcome, as it happens
Report = Callable[[int, int, bool], None]


def shard_attempts_for(episodes: int) -> int:
    """The shard size for a job of ``episodes``: up to 25 attempts, fewer for small jobs so
    they make about 16 shards. It depends on the episode count only, so the dataset's files
    are the same whatever the worker count."""
    return min(MAX_SHARD_ATTEMPTS, max(1, math.ceil(episodes / PARALLEL_SHARDS)))


@dataclass(frozen=True)
class GenerateConfig:
    task: str
    out: Path
    episodes: int
    split: str = "train"
    seed: int = 0
    image_size: tuple[int, int] = (224, 224)
    framing: str = DEFAULT_FRAMING  # sandbox.render: the camera's full view resized, or "crop"
    workers: int = 1
    shard_attempts: int | None = None  # None: what the dataset has, else shard_attempts_for()
    max_steps: int = 200
    agent: str = "oracle"
    oracle_options: tuple[tuple[str, str], ...] = ()  # e.g. (("speed", "original"),)
    prefix_agent: str | None = None  # acts 1..prefix_steps unrecorded steps before ``agent``
    prefix_steps: int = 0
    prefix_options: tuple[tuple[str, str], ...] = ()  # e.g. (("sampling_steps", "10"),)
    ray: str | None = None              # shards as Ray tasks: "local", "auto" or HOST:PORT
    ray_cpus_per_task: float = 1.0
    ray_gpus_per_task: float = 0.0
    ray_retries: int = DEFAULT_RETRIES  # reruns of a shard whose worker process died
    progress: bool = True

    def __post_init__(self) -> None:
        for name in ("episodes", "workers", "shard_attempts", "max_steps"):
            value = getattr(self, name)
            if value is not None and value <= 0:
                raise ValueError(f"{name} must be positive, got {value}")
        if len(self.image_size) != 2 or min(self.image_size) <= 0:
            raise ValueError(f"image size must be two positive ints, got {self.image_size}")
        check_framing_name(self.framing)
        if self.prefix_steps < 0 or (self.prefix_agent is None) != (self.prefix_steps == 0):
            raise ValueError(f"a prefix needs both an agent and a positive step count, got "
                             f"prefix_agent={self.prefix_agent!r}, prefix_steps="
                             f"{self.prefix_steps}")
        if self.prefix_options and self.prefix_agent is None:
            raise ValueError(f"prefix options {dict(self.prefix_options)} need a prefix agent")
        if self.ray is not None:
            self.ray_resources()          # raises on bad resources
            if self.workers != 1:
                raise ValueError(f"--workers {self.workers} with --ray: local worker processes "
                                 f"and Ray tasks do not mix; the cluster's CPUs decide")

    def ray_resources(self) -> RayResources:
        return RayResources(address=self.ray, cpus_per_task=self.ray_cpus_per_task,
                            gpus_per_task=self.ray_gpus_per_task, retries=self.ray_retries)


class ShardError(RuntimeError):
    """A shard's attempt raised: the message names the task, the shard, the attempt and its
    seed; the shards committed before it stay, and the same command resumes."""


@dataclass(frozen=True)
class GenerateProgress:
    """Where a run stands: what ``generate``'s ``on_progress`` gets after every attempt."""
    kept: int       # successful episodes so far, at most the episodes asked for
    attempts: int   # attempts finished so far (this run's and those it resumed), kept or not
    failed: int     # attempts that were not kept


def resolve_task(task: str, split: str) -> str:
    """``cliport-seen`` + split ``train`` -> ``cliport-seen-train`` where that task exists
    (``cliport-seen@lighting=2`` -> ``cliport-seen-train@lighting=2``)."""
    base, sep, levels = task.partition(PERTURB_SEPARATOR)
    candidate = f"{base}-{split}"
    if candidate in tasks():
        task = f"{candidate}{sep}{levels}"
    get_task(task)  # raises with the list of valid names
    return task


def attempt_seed(cfg: GenerateConfig, task: str, attempt: int) -> int:
    spec = get_task(task)
    if spec.episode_seed is not None:
        return int(spec.episode_seed(cfg.seed, attempt))
    # a perturbed task's attempts are seeded as its unperturbed base's
    return episode_seed(cfg.seed, f"{spec.base or task}:{cfg.split}", attempt)


def _shard_json(root: Path, shard: int) -> Path:
    """Where earlier versions kept a shard's summary: next to its folder, written after the
    rename (still read, so that their datasets resume)."""
    return staging_dir(root) / f"{shard_name(shard)}.json"


def _staged_shards(root: Path) -> dict[int, Path]:
    """The committed shard folders under ``root/staging``, by shard."""
    folder = staging_dir(root)
    if not folder.is_dir():
        return {}
    return {int(p.name[6:]): p for p in folder.iterdir()
            if p.is_dir() and p.name.startswith("shard-") and p.name[6:].isdigit()}


def _summary_path(root: Path, shard: int, folder: Path) -> Path | None:
    """A committed shard's summary: inside its folder, else (an earlier version's) beside it."""
    for path in (folder / SHARD_ATTEMPTS, _shard_json(root, shard)):
        if path.is_file():
            return path
    return None


def done_shards(root: Path) -> dict[int, dict[str, Any]]:
    """Summaries of the committed shards: their folder exists with its summary."""
    done = {}
    for shard, folder in sorted(_staged_shards(root).items()):
        summary = _summary_path(root, shard, folder)
        if summary is not None:
            done[shard] = json.loads(summary.read_text())
    return done


def recover_staging(root: Path) -> list[Path]:
    """Remove what a killed run left half-done, so that a run resumes from any instant; returns
    the removed paths. A writer's ``.tmp`` folder and the temporary files of atomic writes
    (killed before their rename) go; so do a shard folder without a summary (an earlier
    version killed between the rename and the summary: its attempts run again) and a summary
    without its folder. A half-finalized dataset needs nothing here: ``finalize`` rewrites
    every file and removes its own temporaries."""
    removed = clean_staging(root) + remove_temporaries(root)
    folders = _staged_shards(root)
    for shard, folder in sorted(folders.items()):
        if _summary_path(root, shard, folder) is None:
            shutil.rmtree(folder)
            removed.append(folder)
    for summary in sorted(staging_dir(root).glob("shard-*.json")):
        shard = summary.stem[6:]
        if not shard.isdigit() or not (summary.with_suffix("")).is_dir():
            summary.unlink()
            removed.append(summary)
    return removed


# -- one shard, in whichever process runs it --------------------------------------------------
# One env per (task, frame size, framing, step cap) in each process: a second dataset in the
# same process with other settings must not reuse the first one's renderer.
_ENVS: dict[tuple, Any] = {}


def _prefix_view(cfg: GenerateConfig, task: str) -> tuple[int, int] | None:
    """The camera frame a prefix agent that sees images (e.g. ``slotdit``) asks for, checked
    against the dataset's framing; None for the oracle alone or a blind prefix."""
    if cfg.prefix_agent is None:
        return None
    size = agent_observation_size(cfg.prefix_agent, task)
    if size is NO_PREFERENCE or size is None:
        return None
    framing = agent_observation_framing(cfg.prefix_agent, task)
    if framing is not None and framing != cfg.framing:
        raise ValueError(f"the prefix agent {cfg.prefix_agent!r} sees frames framed {framing!r};"
                         f" generate with --framing {framing}, not {cfg.framing!r}")
    return tuple(size)


def _env_for(cfg: GenerateConfig, task: str):
    view = _prefix_view(cfg, task)
    key = (task, tuple(cfg.image_size), cfg.framing, cfg.max_steps, view)
    if key not in _ENVS:
        _ENVS[key] = get_task(task).make_env(
            render_mode="rgb_array", image_size=view, render_size=cfg.image_size,
            max_episode_steps=cfg.max_steps, framing=cfg.framing,
        )
    return _ENVS[key]


def run_shard(cfg: GenerateConfig, task: str, shard: int,
              report: Report | None = None) -> dict[str, Any]:
    """Roll out the shard's attempts and write its kept episodes; returns its summary.
    ``report`` hears each attempt's outcome as it happens."""
    root = Path(cfg.out)
    env = _env_for(cfg, task)
    spec = get_task(task)
    writer = ShardWriter(root, shard, fps=env.unwrapped.video_fps,
                         camera_key=f"observation.images.{env.unwrapped.camera}")
    kept, failed = [], []
    attempt = seed = None
    try:
        for attempt in range(shard * cfg.shard_attempts, (shard + 1) * cfg.shard_attempts):
            seed = attempt_seed(cfg, task, attempt)
            agent = make_agent(cfg.agent, spec, env, seed, dict(cfg.oracle_options))
            prefix, steps = None, 0
            if cfg.prefix_agent is not None:
                prefix = make_agent(cfg.prefix_agent, spec, env, seed, dict(cfg.prefix_options))
                steps = int(np.random.default_rng([seed, 1]).integers(1, cfg.prefix_steps + 1))
            record = rollout(env, agent, seed, cfg.max_steps, prefix, steps)
            ok = record is not None and record.success
            if ok:
                record.meta["attempt"] = attempt
                writer.add(record)
                fault_point("shard-episode")
                kept.append(seed)
            else:
                failed.append(seed)
            if report is not None:
                report(shard, attempt, ok)
        summary = {"shard": shard, "task": task, "attempts": cfg.shard_attempts,
                   "kept": len(kept), "kept_seeds": kept, "failed_seeds": failed}
        writer.close(extra_files={SHARD_ATTEMPTS: json.dumps(summary)})
    except Exception as e:  # any failure: the shard is not written, and says which it was
        writer.abort()
        raise ShardError(f"attempt {attempt} (seed {seed}) of shard {shard} of task {task!r} "
                         f"failed: {type(e).__name__}: {e}") from e
    except BaseException:
        writer.abort()
        raise
    return summary


# -- worker processes -------------------------------------------------------------------------
_EVENTS = None  # in a worker process: the queue its attempts' outcomes go to


_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _init_worker(events) -> None:
    global _EVENTS
    _EVENTS = events
    _die_with_parent()


def _die_with_parent() -> None:
    """End this worker process when the main process dies (a SIGKILL leaves it no time to
    stop its pool): the kernel's parent-death signal on Linux, else a thread watching the
    parent pid; either way it writes nothing after its parent is gone."""
    parent = mp.parent_process()
    parent_pid = parent.pid if parent is not None and parent.pid else os.getppid()
    if not _parent_death_signal(signal.SIGKILL):
        threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True,
                         name="watch-parent").start()
    if os.getppid() != parent_pid:  # it died before the signal was set
        os._exit(1)


def _parent_death_signal(signum: int) -> bool:
    """Ask Linux to send ``signum`` to this process when its parent dies; False elsewhere."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signum), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent_pid: int, every: float = 0.2) -> None:
    while os.getppid() == parent_pid:
        time.sleep(every)
    os._exit(1)


def _put_event(shard: int, attempt: int, kept: bool) -> None:
    _EVENTS.put((shard, attempt, kept))


def _worker_run(args: tuple[GenerateConfig, str, int]) -> dict[str, Any]:
    return run_shard(*args, report=_put_event if _EVENTS is not None else None)


def _drain(events, report: Report) -> None:
    """Hand every outcome waiting in ``events`` to ``report``."""
    while True:
        try:
            event = events.get_nowait()
        except queue.Empty:
            return
        report(*event)


def _run_local(cfg: GenerateConfig, task: str, shards: list[int],
               report: Report) -> Iterator[dict[str, Any]]:
    if cfg.workers == 1:
        for s in shards:
            yield run_shard(cfg, task, s, report)
        return
    ctx = mp.get_context("spawn")
    events = ctx.Queue()
    with worker_environ(), terminate_raises(), \
            ctx.Pool(min(cfg.workers, len(shards)), initializer=_init_worker,
                     initargs=(events,)) as pool:
        results = pool.imap_unordered(_worker_run, [(cfg, task, s) for s in shards])
        for _ in shards:
            while True:
                _drain(events, report)
                try:
                    summary = results.next(timeout=0.05)
                except mp.TimeoutError:
                    continue
                break
            _drain(events, report)
            yield summary


def _run_ray(cfg: GenerateConfig, task: str, shards: list[int],
             report: Report) -> Iterator[dict[str, Any]]:
    """The shards as Ray tasks (each as ``run_shard`` in a worker process, writing into
    ``cfg.out``, which every node must see); their summaries as they finish, each attempt's
    outcome reported as it happens. A task whose worker died runs again, up to
    ``cfg.ray_retries`` times (its shard is rewritten from the start)."""
    resources = cfg.ray_resources()
    cfg = dataclasses.replace(cfg, out=Path(cfg.out).resolve())  # workers have other cwds
    with connected(resources) as ray:
        capacity(ray, resources)   # at least one task fits, else say why not
        events = progress_queue()
        remote = ray.remote(_ray_shard).options(**resources.options(),
                                                max_retries=resources.retries)
        pending = {remote.remote(cfg, task, s, events): s for s in shards}
        try:
            while pending:
                _drain(events, report)
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.05)
                if not ready:
                    continue
                shard = pending.pop(ready[0])
                summary = _ray_summary(ray, ready[0], task, shard, resources)
                _drain(events, report)
                yield summary
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
            events.shutdown()


def _ray_shard(cfg: GenerateConfig, task: str, shard: int, events) -> dict[str, Any]:
    """``run_shard`` in a Ray worker, its attempts' outcomes put into ``events``."""
    return run_shard(cfg, task, shard, report=lambda *outcome: events.put(outcome))


def _ray_summary(ray, ref, task: str, shard: int, resources: RayResources) -> dict[str, Any]:
    """The shard's summary, or its error raised here, naming the shard."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as e:
        cause = e.cause   # the shard's own error, raised in the worker
        raise ShardError(f"{cause} (on Ray; the worker's traceback is above)") from e
    except ray.exceptions.RayError as e:
        raise ShardError(f"shard {shard} of task {task!r}: the Ray worker running it died "
                         f"{resources.retries + 1} times (the last: {type(e).__name__}); see "
                         f"the cluster's logs (e.g. out of memory)") from e


# -- the driver -------------------------------------------------------------------------------
class _Tally:
    """Counts attempts and kept episodes as they happen (shards in flight) and as shards end;
    an outcome that arrives after its shard's summary is already counted there."""

    def __init__(self, episodes: int, done: dict[int, dict[str, Any]],
                 listener: Callable[[GenerateProgress], None]) -> None:
        self.episodes, self.listener = episodes, listener
        self.final = {s: (d["attempts"], d["kept"]) for s, d in done.items()}
        self.live: dict[int, dict[int, bool]] = {}

    def attempt(self, shard: int, attempt: int, kept: bool) -> None:
        if shard not in self.final:
            self.live.setdefault(shard, {})[attempt] = kept
            self.listener(self.progress())

    def shard(self, summary: dict[str, Any]) -> None:
        self.final[summary["shard"]] = (summary["attempts"], summary["kept"])
        self.live.pop(summary["shard"], None)
        self.listener(self.progress())

    def progress(self) -> GenerateProgress:
        attempts = sum(a for a, _ in self.final.values()) + sum(map(len, self.live.values()))
        kept = sum(k for _, k in self.final.values()) + \
            sum(sum(outcomes.values()) for outcomes in self.live.values())
        return GenerateProgress(kept=min(kept, self.episodes), attempts=attempts,
                                failed=attempts - kept)


def _used_shards(done: dict[int, dict[str, Any]], episodes: int) -> tuple[int, list[int]]:
    """Kept episodes in the contiguous run of done shards 0, 1, ... that the dataset uses."""
    total, order, s = 0, [], 0
    while s in done and total < episodes:
        total += done[s]["kept"]
        order.append(s)
        s += 1
    return total, order


def _shards_to_run(cfg: GenerateConfig, done: dict[int, dict[str, Any]]) -> list[int]:
    """The next shards not yet done, as many as the kept rate so far says are missing."""
    kept_now = sum(d["kept"] for d in done.values())
    attempts_now = sum(d["attempts"] for d in done.values())
    rate = kept_now / attempts_now if attempts_now else 0.95
    missing_kept = cfg.episodes - _used_shards(done, cfg.episodes)[0]
    wanted = max(1, math.ceil(missing_kept / max(rate, 0.05) / cfg.shard_attempts))
    todo, s = [], 0
    while len(todo) < wanted:
        if s not in done:
            todo.append(s)
        s += 1
    return todo


def _run_shards(cfg: GenerateConfig, task: str, done: dict[int, dict[str, Any]],
                on_progress: Callable[[GenerateProgress], None] | None) -> None:
    """Run shards until the contiguous done ones hold ``cfg.episodes``; ``done`` fills up."""
    run = _run_ray if cfg.ray else _run_local
    with tqdm(total=cfg.episodes, unit="ep", desc=f"generate {task}", disable=not cfg.progress,
              dynamic_ncols=True) as bar:
        def show(progress: GenerateProgress) -> None:
            bar.update(progress.kept - bar.n)
            bar.set_postfix(attempts=progress.attempts, failed=progress.failed)
            if on_progress is not None:
                on_progress(progress)

        tally = _Tally(cfg.episodes, done, show)
        bar.update(tally.progress().kept)
        while _used_shards(done, cfg.episodes)[0] < cfg.episodes:
            for summary in run(cfg, task, _shards_to_run(cfg, done), tally.attempt):
                done[summary["shard"]] = summary
                tally.shard(summary)


def _check_agents(cfg: GenerateConfig, task: str) -> None:
    """A bad prefix agent, or a bad option of either agent: say so before any shard runs."""
    if cfg.prefix_agent is not None and cfg.prefix_agent not in agent_names():
        raise UnknownNameError(f"unknown prefix agent {cfg.prefix_agent!r}; valid agents: "
                               f"{', '.join(agent_names())}")
    _prefix_view(cfg, task)              # a prefix agent that sees other frames: say so now
    if cfg.oracle_options:
        make_agent(cfg.agent, get_task(task), _env_for(cfg, task), 0, dict(cfg.oracle_options))
    if cfg.prefix_options:
        make_agent(cfg.prefix_agent, get_task(task), _env_for(cfg, task), 0,
                   dict(cfg.prefix_options))


def _settle(cfg: GenerateConfig, task: str, root: Path) -> GenerateConfig:
    """``cfg`` with its shard size settled, checked against (or recorded in) ``generate.json``:
    a dataset continues only with the settings it was started with."""
    config_path = root / "generate.json"
    previous = json.loads(config_path.read_text()) if config_path.exists() else None
    if cfg.shard_attempts is None:
        attempts = previous.get("shard_attempts") if previous else None
        cfg = dataclasses.replace(cfg, shard_attempts=attempts or shard_attempts_for(
            cfg.episodes))
    settings = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(cfg).items()
                if k not in ("workers", "ray", "ray_cpus_per_task", "ray_gpus_per_task",
                             "ray_retries", "progress", "out", "episodes")}
    settings["task"] = task
    settings = json.loads(json.dumps(settings))  # tuples -> lists, as read back from disk
    if previous is not None:
        previous.setdefault("framing", LEGACY_FRAMING)
        previous.setdefault("prefix_agent", None)
        previous.setdefault("prefix_steps", 0)
        previous.setdefault("oracle_options", [])
        previous.setdefault("prefix_options", [])
        if previous != settings:
            raise ValueError(f"{root} holds a dataset generated with other settings: {previous}; "
                             f"use another --out or the same settings ({settings})")
    else:
        write_text_atomic(config_path, json.dumps(settings, indent=2))
    return cfg


def generate(cfg: GenerateConfig,
             on_progress: Callable[[GenerateProgress], None] | None = None) -> dict[str, Any]:
    """Generate (or resume) the dataset at ``cfg.out``; returns the final ``info.json`` with
    ``_report``: the episodes in the dataset, the attempts they took and the failed ones
    among them, sizes. ``on_progress`` hears where the run stands after every attempt."""
    task = resolve_task(cfg.task, cfg.split)
    _check_agents(cfg, task)
    root = Path(cfg.out)
    with output_lock(root):     # one writer per dataset folder (a second run is refused)
        return _generate_locked(cfg, task, root, on_progress)


def _generate_locked(cfg: GenerateConfig, task: str, root: Path,
                     on_progress: Callable[[GenerateProgress], None] | None) -> dict[str, Any]:
    """``generate`` once it holds the folder's lock."""
    cfg = _settle(cfg, task, root)
    recover_staging(root)
    done = done_shards(root)
    _run_shards(cfg, task, done, on_progress)
    _, order = _used_shards(done, cfg.episodes)
    env = _env_for(cfg, task)
    failed = sum(len(done[s]["failed_seeds"]) for s in order)
    robot = getattr(getattr(env.unwrapped.task, "robot", None), "name", "unknown")
    finalize(root, order, fps=env.unwrapped.video_fps, robot_type=robot,
             max_episodes=cfg.episodes, extra_info={
                 "sandbox": {"task": task, "split": cfg.split, "agent": cfg.agent,
                             "perturb": dict(get_task(task).perturb),
                             "oracle_options": dict(cfg.oracle_options),
                             "prefix_agent": cfg.prefix_agent,
                             "prefix_steps": cfg.prefix_steps,
                             "prefix_options": dict(cfg.prefix_options),
                             "base_seed": cfg.seed, "image_size": list(cfg.image_size),
                             "framing": cfg.framing,
                             "attempts": sum(done[s]["attempts"] for s in order),
                             "failed_attempts": failed}})
    info = json.loads((root / "meta" / "info.json").read_text())
    attempts = _attempts_used(root)
    info["_report"] = {"kept": info["total_episodes"], "attempts": attempts,
                       "failed": attempts - info["total_episodes"],
                       "dataset_mb": _size_mb(root),
                       "disk_free_gb": shutil.disk_usage(root).free / 1e9}
    return info


def _attempts_used(root: Path) -> int:
    """The attempts the dataset's episodes took: attempts 0 .. its last episode's (shards 0,
    1, ... ran them all), whatever the shards' later attempts did."""
    metas = pq.read_table(root / EXTRAS_EPISODES_PATH, columns=["meta"]).column("meta")
    return int(json.loads(metas[-1].as_py())["attempt"]) + 1


def _size_mb(root: Path) -> float:
    """The dataset's size, without ``staging/`` (kept so a later run can resume or extend;
    its videos are hard links to the final ones)."""
    return sum(p.stat().st_size for p in root.rglob("*")
               if p.is_file() and "staging" not in p.relative_to(root).parts) / 1e6
