"""Pictures of what each perturbation factor does: one image per factor and level of a task's
episode, and a sheet of them all (a row per factor, levels 0-3 across).

Vision factors show the episode's first camera frame; physics and control factors show the
frame after the task's oracle has acted for ``steps`` steps in the perturbed env (the motion
is what they change), so their level 0 is the same moment unperturbed.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np

from sandbox.atomic import atomic_path
from sandbox.perturb.factor import LEVELS, PerturbationError
from sandbox.perturb.perturber import FACTORS

LABEL_HEIGHT = 22


def factor_frame(spec, factor: str, level: int, seed: int, steps: int,
                 size: tuple[int, int] | None = None) -> np.ndarray:
    """The picture of ``factor`` at ``level`` on the task ``spec``'s episode of ``seed``."""
    kwargs = {} if size is None else {"image_size": size}
    env = spec.make_env(render_mode="rgb_array", perturb={factor: level}, **kwargs)
    try:
        obs, info = env.reset(seed=seed)
        if FACTORS[factor].doc.kind != "vision" and spec.make_oracle is not None:
            oracle = spec.make_oracle(env, seed)
            oracle.reset(obs, info)
            for _ in range(steps):
                obs, _, terminated, truncated, _ = env.step(oracle.act(obs))
                if terminated or truncated:
                    break
        return env.render()
    finally:
        env.close()


def _labelled(frame: np.ndarray, text: str) -> np.ndarray:
    band = np.full((LABEL_HEIGHT, frame.shape[1], 3), 255, np.uint8)
    cv2.putText(band, text, (4, LABEL_HEIGHT - 7), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0),
                1, cv2.LINE_AA)
    return np.concatenate([band, frame], axis=0)


def _write_png(path: Path, rgb: np.ndarray) -> None:
    with atomic_path(path) as tmp:   # the temporary name keeps the .png suffix
        if not cv2.imwrite(str(tmp), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
            raise OSError(f"could not write {path}")


def write_sheet(spec, out: Path, factors: Iterable[str] | None = None, seed: int = 0,
                steps: int = 10, size: tuple[int, int] | None = None) -> Path:
    """``out/{factor}_{level}.png`` for every factor that applies to the task and every level,
    and ``out/sheet.png`` with them all; returns the sheet's path."""
    names = list(FACTORS) if factors is None else list(factors)
    unknown = [n for n in names if n not in FACTORS]
    if unknown:
        raise PerturbationError(f"unknown perturbation factors {', '.join(unknown)}; valid "
                                f"factors: {', '.join(FACTORS)}")
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in names:
        try:
            frames = [factor_frame(spec, name, lv, seed, steps, size) for lv in LEVELS]
        except PerturbationError:     # the factor does not apply to this task
            continue
        for lv, frame in zip(LEVELS, frames):
            _write_png(out / f"{name}_{lv}.png", frame)
        rows.append(np.concatenate([_labelled(f, f"{name} {lv}") for lv, f in
                                    zip(LEVELS, frames)], axis=1))
    if not rows:
        raise PerturbationError(f"none of {', '.join(names)} applies to task {spec.name!r}")
    path = out / "sheet.png"
    _write_png(path, np.concatenate(rows, axis=0))
    return path
