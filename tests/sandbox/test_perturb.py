"""Perturbation factors (sandbox.perturb) on the real envs: level 0 is today's env bit for bit,
each factor changes what it claims and nothing else, a perturbed episode has the unperturbed
episode's scene and instruction, and the same seed draws the same perturbation in any process
and after any other episode."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

import sandbox  # noqa: F401  (GL backend before mujoco renders)
from sandbox.perturb import FACTORS, PerturbationError
from sandbox.perturb.factor import ActionFactor, SceneFactor
from sandbox.perturb.perturber import HEADLIGHT_FIELDS, RESTORED_FIELDS
from sandbox.registry import UnknownNameError, get_task

ROOT = Path(__file__).resolve().parents[2]
TASKS = ("lt-block4-b2b", "cliport-seen")
SEED = 11


def _env(task: str, perturb=None):
    return get_task(task).make_env(render_mode="rgb_array", image_size=(90, 160),
                                   perturb=perturb)


def _plain(value):
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in sorted(value.items())}
    return np.asarray(value).tolist()


def _state(obs: dict) -> str:
    """The non-image observation, exactly (as JSON of its values)."""
    return json.dumps(_plain({k: v for k, v in obs.items() if k != "rgb"}))


def _params(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    out = {k: getattr(model, k).copy() for k in RESTORED_FIELDS}
    out["headlight"] = np.concatenate([np.asarray(getattr(model.vis.headlight, k))
                                       for k in HEADLIGHT_FIELDS])
    return out


def _actions(env, n: int = 4) -> list[np.ndarray]:
    rng = np.random.default_rng(3)
    space = env.action_space
    return [rng.uniform(space.low, space.high).astype(np.float32) for _ in range(n)]


def _rollout(env, seed: int = SEED, steps: int = 3):
    obs, info = env.reset(seed=seed)
    frames, states = [obs["rgb"].copy(), env.render()], [_state(obs)]
    for action in _actions(env, steps):
        obs, *_ = env.step(action)
        frames += [obs["rgb"].copy(), env.render()]
        states.append(_state(obs))
    return frames, states, info


@pytest.fixture(scope="module")
def reference():
    """The unperturbed envs and their rollouts."""
    out = {}
    for task in TASKS:
        env = _env(task)
        out[task] = (env, _rollout(env), _params(env.unwrapped.model))
    return out


@pytest.mark.parametrize("task", TASKS)
def test_level_zero_of_every_factor_is_todays_env_bit_for_bit(task, reference):
    env = _env(task, {name: 0 for name in FACTORS})
    frames, states, info = _rollout(env)
    ref_frames, ref_states, ref_info = reference[task][1]
    assert states == ref_states and info.keys() == ref_info.keys()
    assert all(np.array_equal(a, b) for a, b in zip(frames, ref_frames, strict=True))
    assert not env.unwrapped.perturber.active and env.unwrapped.perturb == {}


def _applicable(task: str) -> list[tuple[str, str]]:
    """The factors that apply to ``task`` (the others are refused: see the test of bad
    perturbations)."""
    env = _env(task)
    out = [(task, name) for name, factor in FACTORS.items()
           if factor.applies_to(env.unwrapped.task, env.unwrapped.model,
                                env.unwrapped.controller) is None]
    env.close()
    return out


CASES = [c for task in TASKS for c in _applicable(task)]


@pytest.mark.parametrize(("task", "name"), CASES)
def test_each_factor_changes_what_it_claims_and_nothing_else(task, name, reference):
    factor = FACTORS[name]
    env = _env(task, {name: 2})
    env.reset(seed=SEED)
    params, ref_params = _params(env.unwrapped.model), _unperturbed_params(env)
    frames, states, info = _rollout(env)
    _, (ref_frames, ref_states, _), _ = reference[task]
    # the same scene and instruction as the unperturbed episode of the seed (a resized
    # block's centre rises or sinks with its size: the same place, another height)
    same = _without_heights if name == "block_size" else (lambda state: state)
    assert same(states[0]) == same(ref_states[0])
    assert info["perturbation"]["levels"] == {name: 2}
    changed = {k for k in params if not np.array_equal(params[k], ref_params[k])}
    if isinstance(factor, SceneFactor):
        assert changed and changed <= set(factor.touches), changed
    else:
        assert not changed, changed
    frames_differ = any(not np.array_equal(a, b) for a, b in zip(frames, ref_frames))
    if factor.doc.kind == "vision":
        assert frames_differ                                   # the camera sees it
        assert states == ref_states                            # and the world does not
        return
    if isinstance(factor, ActionFactor) or name == "block_friction":
        assert np.array_equal(frames[0], ref_frames[0])        # the first frame is today's
    if isinstance(factor, ActionFactor):
        assert states != ref_states                            # the motion is another
    elif not (name == "block_friction" and task.startswith("cliport")):
        # friction and mass show once the pusher moves an object (CLIPort's suction lifts
        # its blocks: their friction changes nothing in its first pick-and-places)
        assert _pushed(task, env) != _pushed(task, reference[task][0])


def _unperturbed_params(env) -> dict[str, np.ndarray]:
    """The env's model as its reset of ``SEED`` leaves it without the perturbations' draws
    (a factor may have added to the scene: this env's own model, not the reference's)."""
    u = env.unwrapped
    u.perturber.restore(u.model)
    mujoco.mj_resetData(u.model, u.data)
    u.task.reset(u.model, u.data, np.random.default_rng(SEED))
    return _params(u.model)


def _without_heights(state: str) -> str:
    data = json.loads(state)
    for obj in data.get("state", {}).values():
        obj["position"] = obj["position"][:2]
    return json.dumps(data)


def _pushed(task: str, env) -> list[str]:
    """The states along the oracle's first steps of the reference env's episode (the same
    actions in every env)."""
    oracle_env = _env(task)
    oracle_env.reset(seed=SEED)
    oracle = get_task(task).make_oracle(oracle_env, 0)
    env.reset(seed=SEED)
    oracle_obs, oracle_info = oracle_env.reset(seed=SEED)
    oracle.reset(oracle_obs, oracle_info)
    states = []
    for _ in range(3 if task.startswith("cliport") else 15):
        action = oracle.act(oracle_obs)
        oracle_obs, *_ = oracle_env.step(action)
        obs, *_ = env.step(action)
        states.append(_state(obs))
    return states


def test_the_same_seed_draws_the_same_perturbation_whatever_ran_before_and_in_another_process():
    levels = {name: 3 for name in ("camera_pose", "lighting", "board_texture", "block_size",
                                   "distractors", "block_mass", "image_noise", "action_noise",
                                   "target_offset")}
    env = _env("lt-block4-b2b", levels)
    first = env.reset(seed=SEED)
    env.reset(seed=SEED + 1)
    for action in _actions(env, 2):
        env.step(action)
    again = env.reset(seed=SEED)
    assert first[1]["perturbation"] == again[1]["perturbation"]
    assert np.array_equal(first[0]["rgb"], again[0]["rgb"])
    assert _state(first[0]) == _state(again[0])
    code = ("import json, sandbox, tasks; from sandbox.registry import get_task; "
            f"env = get_task('lt-block4-b2b').make_env(image_size=(90, 160), perturb={levels!r}); "
            f"print(json.dumps(env.reset(seed={SEED})[1]['perturbation']))")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=300, check=False)
    assert run.returncode == 0, run.stderr[-2000:]
    assert json.loads(run.stdout.strip().splitlines()[-1]) == json.loads(
        json.dumps(first[1]["perturbation"]))


def test_a_perturbed_task_name_selects_its_factors_and_is_seeded_as_its_base():
    from sandbox.evaluate import task_episode_seed  # the evaluator's seeds

    spec = get_task("lt-block4-b2b@lighting=2+camera_pose=1")
    assert dict(spec.perturb) == {"camera_pose": 1, "lighting": 2}
    assert spec.base == "lt-block4-b2b" and "perturbed" in spec.tags
    assert spec.make_env(image_size=None).unwrapped.perturb == {"camera_pose": 1, "lighting": 2}
    assert task_episode_seed(0, spec.name, 4) == task_episode_seed(0, "lt-block4-b2b", 4)
    assert get_task("lt-block4-b2b@lighting=0").name == "lt-block4-b2b"


@pytest.mark.parametrize(("name", "message"), [
    ("lt-block4-b2b@lightning=2", "unknown perturbation factor 'lightning'; valid factors: "),
    ("lt-block4-b2b@lighting=4", "level must be one of 0, 1, 2, 3, got 4"),
    ("lt-block4-b2b@lighting", "write FACTOR=LEVEL"),
    ("cliport-seen@action_latency=1", "does not apply to task"),
])
def test_bad_perturbations_are_refused_naming_what_is_valid(name, message):
    with pytest.raises(PerturbationError, match=message):
        get_task(name).make_env(image_size=None)


def test_an_unknown_base_task_is_refused_as_before():
    with pytest.raises(UnknownNameError, match="unknown task 'lt-nope@lighting=2'"):
        get_task("lt-nope@lighting=2")


def test_image_factors_leave_the_segmentation_alone(reference):
    env = _env("lt-block4-b2b", {"image_noise": 3, "image_blur": 3})
    env.reset(seed=SEED)
    ref_env = reference["lt-block4-b2b"][0]
    ref_env.reset(seed=SEED)
    assert np.array_equal(env.unwrapped.segmentation()[0], ref_env.unwrapped.segmentation()[0])
    assert not np.array_equal(env.render(), ref_env.render())


def test_show_perturbations_writes_a_picture_per_factor_and_level_and_the_sheet(tmp_path,
                                                                                reference):
    from sandbox.perturb.sheet import write_sheet  # the picture stack

    sheet = write_sheet(get_task("lt-block4-b2b"), tmp_path, ["lighting", "target_offset"],
                        seed=SEED, steps=5, size=(90, 160))
    import cv2  # to read the pictures back

    names = sorted(p.name for p in tmp_path.glob("*.png"))
    assert names == sorted([f"{f}_{lv}.png" for f in ("lighting", "target_offset")
                            for lv in range(4)] + ["sheet.png"])
    lighting = [cv2.imread(str(tmp_path / f"lighting_{lv}.png")) for lv in range(4)]
    ref_env = reference["lt-block4-b2b"][0]
    ref_env.reset(seed=SEED)
    unperturbed = cv2.cvtColor(ref_env.render(), cv2.COLOR_RGB2BGR)
    assert np.array_equal(lighting[0], unperturbed)          # level 0: today's first frame
    assert all(not np.array_equal(lighting[0], im) for im in lighting[1:])
    assert cv2.imread(str(sheet)).shape[:2] == (2 * (90 + 22), 4 * 160)


def test_the_ood_suite_with_chosen_factors_writes_the_robustness_table_and_plot(tmp_path):
    out = tmp_path / "ood"
    run = subprocess.run(
        [sys.executable, "-m", "sandbox", "eval", "--suite", "ood", "--factors",
         "lighting,target_offset", "--agent", "oracle", "--episodes", "2", "--no-video",
         "--no-progress", "--out", str(out)],
        capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)},
        timeout=600, check=False)
    assert run.returncode == 0, run.stderr[-2000:]
    results = json.loads((out / "results.json").read_text())
    assert len(results["per_task"]) == 1 + 2 * 3            # the baseline and 2 factors x 3
    table = (out / "robustness.md").read_text()
    assert "| `lighting` | vision |" in table and "| `target_offset` | control |" in table
    assert (out / "robustness.png").stat().st_size > 10_000
    assert results["metadata"]["perturbations"]["lt-block4-b2b@lighting=3"] == {"lighting": 3}
    perturbed = [e for e in results["per_episode"] if e["task"] == "lt-block4-b2b@lighting=1"]
    baseline = [e for e in results["per_episode"] if e["task"] == "lt-block4-b2b"]
    assert [e["seed"] for e in perturbed] == [e["seed"] for e in baseline]   # paired episodes
    assert [e["instruction"] for e in perturbed] == [e["instruction"] for e in baseline]
    assert perturbed[0]["perturbation"]["levels"] == {"lighting": 1}
    assert "perturbation" not in baseline[0]
    _check_merged_reports(tmp_path, out, table)


def _sandbox(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sandbox", *args], capture_output=True,
                          text=True, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=600,
                          check=False)


def _check_merged_reports(tmp_path: Path, out: Path, table: str) -> None:
    """`sandbox robustness` makes one report of a run and a later run of another factor, with
    the first run's rows as they were, and refuses runs that do not belong together."""
    more = tmp_path / "ood-more"
    run = _sandbox("eval", "--suite", "ood", "--factors", "distractors", "--agent", "oracle",
                   "--episodes", "2", "--no-video", "--no-progress", "--out", str(more))
    assert run.returncode == 0, run.stderr[-2000:]
    run = _sandbox("robustness", str(out), str(more), "--out", str(tmp_path / "all"))
    assert run.returncode == 0, run.stderr[-2000:]
    merged = (tmp_path / "all" / "robustness.md").read_text()
    rows = [r for r in merged.splitlines() if r.startswith("| `")]
    assert [r.split("`")[1] for r in rows] == ["lighting", "distractors", "target_offset"]
    assert all(r in table.splitlines() for r in rows if "distractors" not in r)
    assert (tmp_path / "all" / "robustness.png").stat().st_size > 10_000
    results = json.loads((more / "results.json").read_text())
    for change, message in ((("metadata", "agent"), "was run with other settings: agent"),
                            (("per_episode", 0, "success"), "with other results")):
        bad = json.loads(json.dumps(results))
        node = bad
        for key in change[:-1]:
            node = node[key]
        node[change[-1]] = "random" if change[-1] == "agent" else not node[change[-1]]
        folder = tmp_path / f"bad-{change[-1]}"
        folder.mkdir()
        (folder / "results.json").write_text(json.dumps(bad))
        run = _sandbox("robustness", str(out), str(folder), "--out", str(tmp_path / "x"))
        assert run.returncode == 2 and message in run.stderr, run.stderr[-2000:]


def test_a_perturbed_dataset_records_its_factors_and_keeps_the_base_tasks_episodes(tmp_path):
    from sandbox.dataset.generator import GenerateConfig, generate  # the video stack
    from sandbox.dataset.reader import SandboxDataset

    infos, data = {}, {}
    for name in ("lt-block4-b2b", "lt-block4-b2b@lighting=2"):
        root = tmp_path / name.replace("@", "_")
        infos[name] = generate(GenerateConfig(task=name, out=root, episodes=2,
                                              image_size=(32, 32), progress=False))
        data[name] = SandboxDataset(root)
    assert infos["lt-block4-b2b@lighting=2"]["sandbox"]["sandbox"]["perturb"] == {"lighting": 2}
    assert infos["lt-block4-b2b"]["sandbox"]["sandbox"]["perturb"] == {}
    plain, lit = data["lt-block4-b2b"], data["lt-block4-b2b@lighting=2"]
    for e in range(2):    # the same seeds, scenes and actions; other pictures
        assert plain.seed(e) == lit.seed(e) and plain.instruction(e) == lit.instruction(e)
        np.testing.assert_array_equal(plain.table(e)["action"], lit.table(e)["action"])
        assert not np.array_equal(plain.frames(e), lit.frames(e))
