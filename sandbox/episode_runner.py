"""One evaluation episode in whichever process runs it: the env (built once per task), a fresh
agent from the episode's seed, the rollout, the video, and the result sent back.

``EpisodeRunner`` is what the evaluator's local loop, its spawned workers and its Ray actors
all run, so every backend gives the same ``per_episode`` entries. An episode that raises stops
the run with ``EpisodeError``, which names the task, the episode and its seed.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

from sandbox.episode import EpisodeSpec, run_episode
from sandbox.eval_config import TASK_DEFAULT, EvalConfig
from sandbox.registry import (
    NO_PREFERENCE,
    UnknownNameError,
    agent_observation_framing,
    agent_observation_size,
    get_task,
    make_agent,
    set_agent_threads,
)
from sandbox.render import DEFAULT_FRAMING
from sandbox.step_reports import StepReport
from sandbox.video import DEFAULT_FPS, write_video



class AgentBuildError(RuntimeError):
    """An agent could not be built for a task (e.g. its module is missing)."""


class EpisodeError(RuntimeError):
    """An episode raised while it ran: the message names the task, the episode and its seed,
    then the original error (chained as ``__cause__`` where it ran in this process)."""


def ask_agent(hook: Callable[[str, str], Any], agent: str, task: str) -> Any:
    """``hook(agent, task)`` (one of the factory's hooks); any error it raises (e.g. missing or
    damaged checkpoints) becomes ``AgentBuildError``, which the command line reports plainly."""
    try:
        return hook(agent, task)
    except Exception as e:  # the agent's own error says what is wrong
        raise AgentBuildError(f"could not build agent {agent!r} for task {task!r}: "
                              f"{type(e).__name__}: {e}") from e


def video_name(task: str, episode: int, success: bool) -> str:
    safe = re.sub(r"[^A-Za-z0-9._-]", "_", task)
    return f"{safe}_{episode}_{'success' if success else 'failure'}.mp4"


class EpisodeRunner:
    """Runs specs in this process: one env per task (built on first use), a fresh agent per
    episode, the video written here so frames never cross process boundaries (into
    ``video_dir``, the run's out folder unless given). ``on_step`` hears of every step of the
    running episode (``Throttle`` it where that costs)."""

    def __init__(self, config: EvalConfig, on_step: StepReport | None = None,
                 video_dir: Path | None = None) -> None:
        self.config = config
        self.on_step = on_step
        self.video_dir = Path(config.out if video_dir is None else video_dir)
        self._envs: dict[str, Any] = {}

    def image_size(self, task: str):
        """The configured size; the task's default unless the agent asks for its own."""
        size = self.config.image_size
        if size == TASK_DEFAULT:
            wanted = ask_agent(agent_observation_size, self.config.agent, task)
            if wanted is not NO_PREFERENCE:
                size = wanted
            elif get_task(task).image_size is not None:
                size = get_task(task).image_size
        return size

    def framing(self, task: str) -> str:
        """The configured framing, else the one the agent's slot model was trained on, else
        the task's own."""
        if self.config.framing is not None:
            return self.config.framing
        return (ask_agent(agent_observation_framing, self.config.agent, task)
                or get_task(task).framing or DEFAULT_FRAMING)

    def env(self, task: str):
        if task not in self._envs:
            size = self.image_size(task)
            sizes = {} if size == TASK_DEFAULT else {"image_size": size, "render_size": size}
            self._envs[task] = get_task(task).make_env(
                render_mode="rgb_array" if self.config.video else None,
                max_episode_steps=self.config.max_steps, framing=self.framing(task), **sizes,
            )
        return self._envs[task]

    def __call__(self, spec: EpisodeSpec) -> dict[str, Any]:
        """The episode's result: its ``entry`` (a ``per_episode`` record), timings, and what
        the observations and the agent's settings were."""
        try:
            return self._run(spec)
        except (AgentBuildError, EpisodeError):
            raise
        except Exception as e:  # any failure of the episode: say which one it was
            raise EpisodeError(f"episode {spec.episode} of task {spec.task!r} (seed "
                               f"{spec.seed}, agent {spec.agent!r}) failed: "
                               f"{type(e).__name__}: {e}") from e

    def _run(self, spec: EpisodeSpec) -> dict[str, Any]:
        env = self.env(spec.task)
        try:
            # the same thread count in one process and in N workers: the same arithmetic
            set_agent_threads(spec.agent, self.config.agent_threads)
            agent = make_agent(spec.agent, get_task(spec.task), env, spec.agent_seed,
                               dict(self.config.agent_options))
        except (ImportError, AttributeError, UnknownNameError, ValueError, OSError) as e:
            raise AgentBuildError(
                f"could not build agent {spec.agent!r} for task {spec.task!r}: "
                f"{type(e).__name__}: {e}"
            ) from e
        on_step = None if self.on_step is None else partial(self.on_step, spec)
        try:
            result = run_episode(spec, env, agent, record_video=self.config.video,
                                 on_step=on_step)
        finally:
            agent.close()
        agent_s = dict(agent.timings())
        settings = agent.settings()   # the options it ran with, defaults resolved
        if self.config.video:
            result.frames = agent.video_frames(result.frames)  # e.g. slot masks beside frames
        entry = result.record()
        entry["video"] = None
        if self.config.video:
            entry["video"] = self.write_video(spec, env, result)
        size = env.unwrapped.image_size
        return {"entry": entry, "wall_s": result.wall_s, "agent_s": agent_s,
                "image_size": None if size is None else list(size),
                "framing": env.unwrapped.framing,
                "agent_settings": None if settings is None else dict(settings)}

    def write_video(self, spec: EpisodeSpec, env, result) -> str:
        """The episode's mp4 in the video folder (replacing one of the other outcome); its
        name."""
        name = video_name(spec.task, spec.episode, result.success)
        out = self.video_dir
        write_video(out / name, result.frames, fps=getattr(env.unwrapped, "video_fps",
                                                            DEFAULT_FPS),
                    caption=result.instruction if self.config.caption else None)
        stale = out / video_name(spec.task, spec.episode, not result.success)
        stale.unlink(missing_ok=True)  # from an earlier run into the same folder
        return name

    def close(self) -> None:
        for env in self._envs.values():
            env.close()
        self._envs.clear()
