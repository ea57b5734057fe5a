"""Where a step's time goes: a LanguageTable step (no image, the agents' 224x224 observation,
the original's 320x180 frame) and a CLIPort pick-and-place, split into IK (mink's QP build, the
QP solve, the rest: limits check, integration, kinematics), physics, rendering and the rest
(task, reward, observation, Python).

    python bench/step_profile.py [--steps 300] [--primitives 10] [--out bench/results/step_profile.json]

The split comes from timers wrapped around the few calls that own the time (``IKSolver.solve``,
mink's ``build_ik``, ``qpsolvers.solve_problem``, ``ArmBinding.drive``, ``Renderer.rgb``), so
it costs a few microseconds a call, not a profiler's per-function overhead; an untimed run of
the same steps is reported beside it. Absolute times vary with the machine and its
load: read the shares, and take speed ratios against the originals from one run of
``../shared/originals/sidebyside.sh`` (``make sidebyside``).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import time
from collections import defaultdict
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import qpsolvers

import sandbox
from sandbox.atomic import write_text_atomic
from sandbox.control import ArmBinding, IKSolver
from sandbox.render import Renderer

MINK_SOLVE = importlib.import_module("mink.solve_ik")   # the module (mink.solve_ik is also a name)
# (owner, attribute, part): the calls timed; nested parts are subtracted from their parent
TIMED = ((IKSolver, "solve", "ik"), (MINK_SOLVE, "build_ik", "ik_build"),
         (qpsolvers, "solve_problem", "ik_qp"), (ArmBinding, "drive", "physics"),
         (Renderer, "rgb", "render"))


@contextmanager
def timers(spent: dict[str, float] | None = None, calls: dict[str, int] | None = None):
    """Seconds spent in, and calls of, each part of ``TIMED`` while the block runs, added to
    ``spent`` and ``calls`` when given (the wrappers removed after it, whatever happens)."""
    spent = defaultdict(float) if spent is None else spent
    calls = defaultdict(int) if calls is None else calls
    saved = [(owner, name, getattr(owner, name)) for owner, name, _ in TIMED]

    def timed(fn, part):
        def wrapper(*args, **kwargs):
            t = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[part] += time.perf_counter() - t
                calls[part] += 1
        return wrapper

    for (owner, name, fn), (_, _, part) in zip(saved, TIMED):
        setattr(owner, name, timed(fn, part))
    try:
        yield spent, calls
    finally:
        for owner, name, fn in saved:
            setattr(owner, name, fn)


def split(spent: dict[str, float], calls: dict[str, int], total_s: float,
          n: int) -> dict[str, float]:
    """Milliseconds a step and shares of the total for each exclusive part, and the QPs a
    step solved."""
    ik, build, qp = spent["ik"], spent["ik_build"], spent["ik_qp"]
    parts = {"ik_build": build, "ik_qp": qp, "ik_rest": ik - build - qp,
             "physics": spent["physics"], "render": spent["render"]}
    parts["rest"] = total_s - sum(parts.values())
    out = {"ms_per_call": 1e3 * total_s / n, "qp_solves_per_call": calls["ik_qp"] / n}
    for name, s in parts.items():
        out[f"{name}_ms"] = 1e3 * s / n
        out[f"{name}_share"] = s / total_s
    return out


def language_table(blocks: str, image, framing: str, steps: int) -> dict:
    """One episode of ``steps`` random 0.1 m actions from ``reset(seed=0)``, untimed and then
    timed."""
    from tasks.language_table.env import make_env

    env = make_env(blocks, "b2b", image_size=image, framing=framing)
    actions = np.random.default_rng(0).uniform(-0.1, 0.1, (steps, 2))

    def run() -> tuple[float, dict, dict]:
        env.reset(seed=0)
        before = stage_timers(env.data)
        t = time.perf_counter()
        for a in actions:
            env.step(a)
        return time.perf_counter() - t, before, stage_timers(env.data)

    plain = run()[0]
    with timers() as (spent, calls):
        total, before, after = run()
    stages = stage_split(before, after, env, steps)
    env.close()
    return {**split(spent, calls, total, steps), "untimed_ms_per_call": 1e3 * plain / steps,
            "physics_stages_us_per_substep": stages}


# MuJoCo's own timers of mj_step's stages (mjtTimer), exclusive of each other
STAGES = ("POS_KINEMATICS", "POS_INERTIA", "POS_COLLISION", "POS_MAKE", "POS_PROJECT",
          "VELOCITY", "ACTUATION", "CONSTRAINT", "ADVANCE")


def stage_timers(data) -> dict[str, tuple[float, int]]:
    """MuJoCo's timers of the whole step and its stages: (seconds, calls) each, so far."""
    import mujoco

    out = {}
    for name in ("STEP", *STAGES):
        timer = data.timer[int(getattr(mujoco.mjtTimer, f"mjTIMER_{name}"))]
        out[name] = (timer.duration, timer.number)
    return out


def stage_split(before: dict, after: dict, env, steps: int) -> dict[str, float]:
    """Microseconds a physics substep spent in each of mj_step's stages between two readings
    of ``stage_timers`` (``STEP`` the whole substep, ``other`` what the stages leave), with the
    scene's size (degrees of freedom, contacts and constraint rows at the end)."""
    n = after["STEP"][1] - before["STEP"][1]
    if n == 0:
        raise RuntimeError("MuJoCo's timers did not count any mj_step")
    us = {k: 1e6 * (after[k][0] - before[k][0]) / n for k in after}
    us["other"] = us["STEP"] - sum(us[k] for k in STAGES)
    return {**us, "substeps_per_step": n / steps, "nv": int(env.model.nv),
            "ncon": int(env.data.ncon), "nefc": int(env.data.nefc)}


def cliport(primitives: int) -> dict:
    """The oracle's first pick-and-place of ``primitives`` episodes (seeds 0, 1, ...), the
    step alone timed."""
    from tasks.cliport.env import make_env
    from tasks.cliport.oracle import PutBlockInBowlOracle

    env = make_env("seen", "test")
    oracle = PutBlockInBowlOracle(env)
    total, spent, calls = 0.0, defaultdict(float), defaultdict(int)
    for seed in range(primitives):
        obs, info = env.reset(seed=seed)
        oracle.reset(obs, info)
        action = oracle.act(obs)
        with timers(spent, calls):
            t = time.perf_counter()
            env.step(action)
            total += time.perf_counter() - t
    env.close()
    return split(spent, calls, total, primitives)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=300, help="LanguageTable steps per case")
    ap.add_argument("--primitives", type=int, default=10, help="CLIPort pick-and-places")
    ap.add_argument("--out", default="bench/results/step_profile.json")
    args = ap.parse_args()
    cases = {}
    for blocks in ("block4", "block8"):
        for label, image, framing in (("no_image", None, "squash"),
                                      ("224_squash", (224, 224), "squash"),
                                      ("320x180", (180, 320), "squash")):
            cases[f"{blocks}_{label}"] = language_table(blocks, image, framing, args.steps)
    cases["cliport_pick_and_place"] = cliport(args.primitives)
    report = {"date": datetime.now(UTC).isoformat(timespec="seconds"),
              "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
              "load_average_1min": os.getloadavg()[0], "gl_backend": sandbox.GL_BACKEND,
              "cases": cases}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out, json.dumps(report, indent=2))
    names = ("ik_build", "ik_qp", "ik_rest", "physics", "render", "rest")
    print(f"{'case':28s} {'ms':>7s} " + " ".join(f"{n:>9s}" for n in names))
    for case, r in cases.items():
        print(f"{case:28s} {r['ms_per_call']:7.2f} "
              + " ".join(f"{100 * r[n + '_share']:8.1f}%" for n in names))
    for case, r in cases.items():
        if "physics_stages_us_per_substep" in r:
            st = r["physics_stages_us_per_substep"]
            print(f"{case}: a substep {st['STEP']:.1f} us ({st['substeps_per_step']:.0f} a "
                  f"step; nv {st['nv']}, {st['ncon']} contacts, {st['nefc']} rows): "
                  + ", ".join(f"{k.lower()} {st[k]:.1f}" for k in (*STAGES, "other")))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
