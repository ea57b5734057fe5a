"""Generate a dataset of successful oracle episodes: sharded, resumable, parallel, distributed.

The unit of work is a *shard*: attempts ``[s K, (s + 1) K)`` of a task, each attempt one seeded
episode (the task's own seed scheme, e.g. CLIPort's, or a hash of task, split and attempt).
A shard keeps its successful episodes (failures are counted) and is written by one
``ShardWriter`` under a temporary name, then renamed, then summarised in ``shard-XXXXX.json``;
a shard counts as done only when both exist. Killing the generator at any moment loses at most
the shards in flight; running the same command again cleans the leftovers and continues.
The dataset is the first ``episodes`` kept episodes in shard order, so the same command gives
the same episodes however many workers ran and however often it was resumed. ``finalize``
then writes the LeRobot v3.0 layout.

Workers are processes started with "spawn" (each builds its own env and renderer, one
llvmpipe thread) or, with ``ray``, Ray tasks on a cluster (``auto``, an address, or ``local``).
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from sandbox.atomic import write_text_atomic
from sandbox.dataset.rollout import rollout
from sandbox.dataset.finalize import finalize
from sandbox.dataset.shard_writer import ShardWriter
from sandbox.dataset.staging import clean_staging
from sandbox.evaluate import episode_seed, terminate_raises, worker_environ
from sandbox.registry import (NO_PREFERENCE, UnknownNameError, agent_names,
                              agent_observation_framing, agent_observation_size, get_task,
                              make_agent, tasks)
from sandbox.render import DEFAULT_FRAMING, LEGACY_FRAMING, check_framing_name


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
    shard_attempts: int = 25
    max_steps: int = 200
    agent: str = "oracle"
    oracle_options: tuple[tuple[str, str], ...] = ()  # e.g. (("speed", "original"),)
    prefix_agent: str | None = None  # acts 1..prefix_steps unrecorded steps before ``agent``
    prefix_steps: int = 0
    prefix_options: tuple[tuple[str, str], ...] = ()  # e.g. (("sampling_steps", "10"),)
    ray: str | None = None
    progress: bool = True

    def __post_init__(self) -> None:
        for name in ("episodes", "workers", "shard_attempts", "max_steps"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if len(self.image_size) != 2 or min(self.image_size) <= 0:
            raise ValueError(f"image size must be two positive ints, got {self.image_size}")
        check_framing_name(self.framing)
        if self.prefix_steps < 0 or (self.prefix_agent is None) != (self.prefix_steps == 0):
            raise ValueError(f"a prefix needs both an agent and a positive step count, got "
                             f"prefix_agent={self.prefix_agent!r}, prefix_steps="
                             f"{self.prefix_steps}")
        if self.prefix_options and self.prefix_agent is None:
            raise ValueError(f"prefix options {dict(self.prefix_options)} need a prefix agent")


def resolve_task(task: str, split: str) -> str:
    """``cliport-seen`` + split ``train`` -> ``cliport-seen-train`` where that task exists."""
    candidate = f"{task}-{split}"
    if candidate in tasks():
        return candidate
    get_task(task)  # raises with the list of valid names
    return task


def attempt_seed(cfg: GenerateConfig, task: str, attempt: int) -> int:
    scheme = get_task(task).episode_seed
    if scheme is not None:
        return int(scheme(cfg.seed, attempt))
    return episode_seed(cfg.seed, f"{task}:{cfg.split}", attempt)


def _shard_json(root: Path, shard: int) -> Path:
    return root / "staging" / f"shard-{shard:05d}.json"


def done_shards(root: Path) -> dict[int, dict[str, Any]]:
    """Summaries of shards whose data and summary both exist."""
    done = {}
    for summary in sorted((root / "staging").glob("shard-*.json")):
        shard = int(summary.stem.split("-")[1])
        if (root / "staging" / f"shard-{shard:05d}").is_dir():
            done[shard] = json.loads(summary.read_text())
    return done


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


def run_shard(cfg: GenerateConfig, task: str, shard: int) -> dict[str, Any]:
    """Roll out the shard's attempts and write its kept episodes; returns its summary."""
    root = Path(cfg.out)
    env = _env_for(cfg, task)
    spec = get_task(task)
    writer = ShardWriter(root, shard, fps=env.unwrapped.video_fps,
                         camera_key=f"observation.images.{env.unwrapped.camera}")
    kept, failed = [], []
    try:
        for attempt in range(shard * cfg.shard_attempts, (shard + 1) * cfg.shard_attempts):
            seed = attempt_seed(cfg, task, attempt)
            agent = make_agent(cfg.agent, spec, env, seed, dict(cfg.oracle_options))
            prefix, steps = None, 0
            if cfg.prefix_agent is not None:
                prefix = make_agent(cfg.prefix_agent, spec, env, seed, dict(cfg.prefix_options))
                steps = int(np.random.default_rng([seed, 1]).integers(1, cfg.prefix_steps + 1))
            record = rollout(env, agent, seed, cfg.max_steps, prefix, steps)
            if record is not None and record.success:
                record.meta["attempt"] = attempt
                writer.add(record)
                kept.append(seed)
            else:
                failed.append(seed)
        writer.close()
    except BaseException:
        writer.abort()
        raise
    summary = {"shard": shard, "task": task, "attempts": cfg.shard_attempts,
               "kept": len(kept), "kept_seeds": kept, "failed_seeds": failed}
    write_text_atomic(_shard_json(root, shard), json.dumps(summary))
    return summary


def _worker_run(args: tuple[GenerateConfig, str, int]) -> dict[str, Any]:
    return run_shard(*args)


# -- the driver -------------------------------------------------------------------------------
def _run_local(cfg: GenerateConfig, task: str, shards: list[int]) -> Iterator[dict[str, Any]]:
    if cfg.workers == 1:
        for s in shards:
            yield run_shard(cfg, task, s)
        return
    with worker_environ(), terminate_raises():
        with mp.get_context("spawn").Pool(min(cfg.workers, len(shards))) as pool:
            yield from pool.imap_unordered(_worker_run, [(cfg, task, s) for s in shards])


def _run_ray(cfg: GenerateConfig, task: str, shards: list[int]) -> Iterator[dict[str, Any]]:
    try:
        import ray
    except ImportError as err:
        raise RuntimeError("--ray needs Ray: pip install 'slotdit-sandbox[ray]'") from err
    if not ray.is_initialized():
        address = None if cfg.ray == "local" else cfg.ray
        ray.init(address=address, runtime_env={"env_vars": {"LP_NUM_THREADS": "1"}},
                 include_dashboard=False, log_to_driver=False)
    remote = ray.remote(num_cpus=1)(run_shard)
    pending = [remote.remote(cfg, task, s) for s in shards]
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        yield ray.get(ready[0])


def generate(cfg: GenerateConfig) -> dict[str, Any]:
    """Generate (or resume) the dataset at ``cfg.out``; returns the final ``info.json``."""
    from tqdm import tqdm

    task = resolve_task(cfg.task, cfg.split)
    if cfg.prefix_agent is not None and cfg.prefix_agent not in agent_names():
        raise UnknownNameError(f"unknown prefix agent {cfg.prefix_agent!r}; valid agents: "
                               f"{', '.join(agent_names())}")
    _prefix_view(cfg, task)              # a prefix agent that sees other frames: say so now
    if cfg.oracle_options:               # a bad option or value: say so before any shard runs
        make_agent(cfg.agent, get_task(task), _env_for(cfg, task), 0, dict(cfg.oracle_options))
    if cfg.prefix_options:
        make_agent(cfg.prefix_agent, get_task(task), _env_for(cfg, task), 0,
                   dict(cfg.prefix_options))
    root = Path(cfg.out)
    root.mkdir(parents=True, exist_ok=True)
    config_path = root / "generate.json"
    settings = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(cfg).items()
                if k not in ("workers", "ray", "progress", "out", "episodes")}
    settings["task"] = task
    settings = json.loads(json.dumps(settings))  # tuples -> lists, as read back from disk
    if config_path.exists():
        previous = json.loads(config_path.read_text())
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
    clean_staging(root)
    done = done_shards(root)

    def prefix_kept() -> tuple[int, list[int]]:
        """Kept episodes in the contiguous run of done shards 0, 1, ... that the dataset uses."""
        total, order, s = 0, [], 0
        while s in done and total < cfg.episodes:
            total += done[s]["kept"]
            order.append(s)
            s += 1
        return total, order

    run = _run_ray if cfg.ray else _run_local
    with tqdm(total=cfg.episodes, unit="ep", desc=f"generate {task}", disable=not cfg.progress,
              dynamic_ncols=True) as bar:
        bar.update(min(prefix_kept()[0], cfg.episodes))
        while prefix_kept()[0] < cfg.episodes:
            kept_now = sum(d["kept"] for d in done.values())
            attempts_now = sum(d["attempts"] for d in done.values())
            rate = kept_now / attempts_now if attempts_now else 0.95
            missing_kept = cfg.episodes - prefix_kept()[0]
            wanted = max(1, math.ceil(missing_kept / max(rate, 0.05) / cfg.shard_attempts))
            todo, s = [], 0
            while len(todo) < wanted:
                if s not in done:
                    todo.append(s)
                s += 1
            for summary in run(cfg, task, todo):
                done[summary["shard"]] = summary
                bar.update(min(summary["kept"], max(0, cfg.episodes - bar.n)))
                attempts = sum(d["attempts"] for d in done.values())
                bar.set_postfix(kept=sum(d["kept"] for d in done.values()),
                                failed=attempts - sum(d["kept"] for d in done.values()))
    total, order = prefix_kept()
    env = _env_for(cfg, task)
    failed = sum(len(done[s]["failed_seeds"]) for s in order)
    finalize(root, order, fps=env.unwrapped.video_fps, robot_type=getattr(getattr(env.unwrapped.task, "robot", None), "name", "unknown"),
                    max_episodes=cfg.episodes, extra_info={
                        "sandbox": {"task": task, "split": cfg.split, "agent": cfg.agent,
                                    "oracle_options": dict(cfg.oracle_options),
                                    "prefix_agent": cfg.prefix_agent,
                                    "prefix_steps": cfg.prefix_steps,
                                    "prefix_options": dict(cfg.prefix_options),
                                    "base_seed": cfg.seed, "image_size": list(cfg.image_size),
                                    "framing": cfg.framing,
                                    "attempts": sum(done[s]["attempts"] for s in order),
                                    "failed_attempts": failed}})
    info = json.loads((root / "meta" / "info.json").read_text())
    usage = shutil.disk_usage(root)
    info["_report"] = {"kept": min(total, cfg.episodes), "failed": failed,
                       "dataset_mb": _size_mb(root), "disk_free_gb": usage.free / 1e9}
    return info


def _size_mb(root: Path) -> float:
    """The dataset's size, without ``staging/`` (kept so a later run can resume or extend;
    its videos are hard links to the final ones)."""
    return sum(p.stat().st_size for p in root.rglob("*")
               if p.is_file() and "staging" not in p.relative_to(root).parts) / 1e6
