"""The loop every trainer in ``agents`` runs (slot model, SlotDiT, IDM, state readout).

``run_loop`` takes training steps until ``Schedule.steps`` or the ``max_minutes`` deadline,
validates every ``val_every`` steps and writes a checkpoint every ``ckpt_every`` (by default at
each validation). Where it stops, it validates the weights it stops with unless that step was
just validated, and writes a last checkpoint, so a run stopped by the deadline between two
validations records the scores of the weights it saved. The trainer supplies three callables:

- ``train_step(step)``: one optimiser step from the batch of step ``step``; returns the scalars
  to log (``loss`` at least; ``lr`` where it has a schedule);
- ``validate(step)``: the validation scores of the current weights (a dict, its floats logged);
- ``checkpoint(step, wall_s, last)``: write the weights, config and training state atomically.

Logs: ``train.csv`` (step, wall seconds, the step's scalars, every ``log_every`` steps and step
1) where ``train_fields`` are given, ``val.csv`` (step, wall seconds, the last training loss as
``train_loss``, the scores), TensorBoard events with ``tensorboard=True`` where the package is
installed, and a progress bar with rate and ETA. ``wall_s`` counts the training steps and the
validations, not the checkpoint writes; a resumed run continues its step count and wall clock.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from agents.csvlog import CsvLog


@dataclass(frozen=True)
class Schedule:
    steps: int                          # total steps (a resumed run goes on to this count)
    val_every: int
    ckpt_every: int | None = None       # None: a checkpoint at each validation
    log_every: int = 10
    max_minutes: float | None = None    # wall-clock limit of this invocation

    def __post_init__(self) -> None:
        for name in ("steps", "val_every", "log_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.ckpt_every is not None and self.ckpt_every < 1:
            raise ValueError(f"ckpt_every must be at least 1 (or None), got {self.ckpt_every}")


def _tensorboard(out: Path):
    try:
        # tensorboard is an optional dependency
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:       # tensorboard is optional; the CSV logs are always written
        return None
    return SummaryWriter(str(out / "tb"))


def run_loop(out: Path, name: str, schedule: Schedule,
             train_step: Callable[[int], dict[str, float]],
             validate: Callable[[int], dict[str, Any]],
             checkpoint: Callable[[int, float, dict[str, Any]], None], *,
             val_fields: list[str], train_fields: list[str] | None = None,
             start: tuple[int, float] = (0, 0.0),
             describe: Callable[[dict[str, Any]], str] | None = None,
             tensorboard: bool = False, progress: bool = True) -> dict[str, Any]:
    """Run training from ``start`` (step, wall seconds: a resumed run's) and return
    ``{"step", "wall_s", **the last validation}``. ``describe`` turns scores into the line the
    progress bar prints after each validation."""
    step, wall = start
    vlog = CsvLog(out / "val.csv", ["step", "wall_s", *val_fields])
    log = None if train_fields is None else CsvLog(out / "train.csv",
                                                   ["step", "wall_s", *train_fields])
    tb = _tensorboard(out) if tensorboard else None
    last: dict[str, Any] = {}
    validated = -1                       # the step `last` was measured at
    scalars: dict[str, float] = {}
    ckpt_every = schedule.ckpt_every or schedule.val_every
    deadline = (None if schedule.max_minutes is None
                else time.monotonic() + 60 * schedule.max_minutes)
    bar = tqdm(total=schedule.steps, initial=step, desc=name, unit="step",
               disable=not progress, dynamic_ncols=True)

    def do_validate() -> dict[str, Any]:
        nonlocal wall, validated
        t0 = time.monotonic()
        scores = validate(step)
        wall += time.monotonic() - t0
        validated = step
        vlog.write({"step": step, "wall_s": round(wall, 1),
                    "train_loss": scalars.get("loss"), **scores})
        if tb is not None:
            for k, v in scores.items():
                if isinstance(v, float):
                    tb.add_scalar(f"val/{k}", v, step)
        if describe is not None:
            bar.write(f"step {step}: {describe(scores)}")
        return scores

    try:
        while step < schedule.steps:
            t0 = time.monotonic()
            if deadline is not None and t0 > deadline:
                break
            scalars = train_step(step)
            step += 1
            wall += time.monotonic() - t0
            if step % schedule.log_every == 0 or step == 1:
                if log is not None:
                    log.write({"step": step, "wall_s": round(wall, 2), **scalars})
                if tb is not None:
                    for k, v in scalars.items():
                        tb.add_scalar(f"train/{k}", v, step)
                bar.set_postfix(loss=f"{scalars['loss']:.4f}")
            bar.update(1)
            if step % schedule.val_every == 0:
                last = do_validate()
            if step % ckpt_every == 0:
                checkpoint(step, wall, last)
        if validated != step:        # stopped between validations, or resumed at the end
            last = do_validate()
        checkpoint(step, wall, last)
    finally:
        bar.close()
        vlog.close()
        if log is not None:
            log.close()
        if tb is not None:
            tb.close()
    return {"step": step, "wall_s": wall, **last}
