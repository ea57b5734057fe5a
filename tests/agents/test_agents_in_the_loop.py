"""The SlotDiT agents in the loop, end to end through ``sandbox eval``, with real (tiny)
trained checkpoints shipped into a checkpoint folder: slot model, SlotDiT and IDM on image
slots, the same on state slots, and a readout from image slots to state slots. Also: actions reach the joints through mink's IK, and
missing, corrupt and wrong-task checkpoints give clear errors."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from agents.checkpoint import ENV_VAR, INDEX, CheckpointError, resolve
from agents.idm.model import IDMConfig
from agents.idm.train import train_idm
from agents.readout.train import train_readout
from agents.ship import ship
from agents.slotdit.diffusion import DiffusionConfig
from agents.slotdit.model import DiTConfig
from agents.slotdit.train import TrainConfig, train_slotdit
from agents.slots.encode import encode_slots
from agents.slots.train import load_model, train_slots
from agents.state_slots import state_slots
from agents.control.video import HEADER
from sandbox import cli
from sandbox.evaluate import task_episode_seed
from sandbox.registry import get_task, make_agent

TINY_DIT = DiTConfig(preset="tiny", hidden=32, depth=1, heads=2, window=4)
DIFF = DiffusionConfig(window=4, history=2, sampling_steps=2)
TCFG = TrainConfig(steps=4, batch_size=4, val_episodes=2, val_sampling_steps=2, warmup_steps=1)
IDM = IDMConfig(width=32, depth=1, heads=2, mlp=64)
TASK = "lt-block4-b2b"


@pytest.fixture(scope="module")
def checkpoints(lt_dataset, tiny_slot_config, tmp_path_factory):
    """A checkpoint folder with an index, as ``assets/checkpoints`` is laid out."""
    torch.manual_seed(0)
    work = tmp_path_factory.mktemp("runs")
    root = tmp_path_factory.mktemp("checkpoints")
    train_slots(tiny_slot_config, lt_dataset, work / "slots", val_every=6, ckpt_every=6,
                val_clips=2, progress=False)
    slots = encode_slots(load_model(work / "slots"), lt_dataset, str(work / "slots"),
                         progress=False).save(work / "slots.safetensors")
    state = state_slots(lt_dataset, progress=False).save(work / "state.safetensors")
    for name, lat in (("img", slots), ("state", state)):
        train_slotdit(lat, work / f"dit_{name}", TINY_DIT, DIFF, TCFG, val_every=4,
                      ckpt_every=4, progress=False)
        train_idm(lat, work / f"idm_{name}", IDM, steps=4, batch_size=8, val_every=4,
                  progress=False)
    train_readout(slots, state, work / "readout", steps=4, val_every=4, progress=False)
    for run in ("slots", "dit_img", "idm_img", "dit_state", "idm_state", "readout"):
        ship(work / run, root / run, ["(test)"], {})
    index = {"language_table": {
        "slotdit": {"slots": "slots", "predictor": "dit_img", "idm": "idm_img"},
        "gt-slots": {"slots": "slots", "idm": "idm_img"},
        "slotdit-state": {"predictor": "dit_state", "idm": "idm_state"},
        "gt-slots-state": {"idm": "idm_state"},
        "slotdit-readout": {"slots": "slots", "readout": "readout", "predictor": "dit_state",
                            "idm": "idm_state"},
        "gt-slots-readout": {"slots": "slots", "readout": "readout", "idm": "idm_state"}}}
    (root / INDEX).write_text(json.dumps(index))
    return root


def _eval(tmp_path, agent, *extra):
    out = tmp_path / agent
    code = cli.main(["eval", "--task", TASK, "--agent", agent, "--episodes", "1",
                     "--max-steps", "12", "--out", str(out), "--no-progress", *extra])
    return code, out


@pytest.mark.parametrize("agent", ["slotdit", "slotdit-state", "gt-slots", "gt-slots-state",
                                   "slotdit-readout", "gt-slots-readout"])
def test_each_agent_runs_an_episode_through_the_cli(agent, checkpoints, tmp_path, monkeypatch):
    monkeypatch.setenv(ENV_VAR, str(checkpoints))
    code, out = _eval(tmp_path, agent, "--agent-option", "sampling_steps=2")
    assert code == 0
    results = json.loads((out / "results.json").read_text())
    (entry,) = results["per_episode"]
    assert entry["steps"] >= 1 and entry["video"]
    meta = results["metadata"]
    assert meta["agent_options"] == {"sampling_steps": "2"}
    # the image agents get the camera size their slot model was trained on (the data's 96x96)
    assert meta["image_size"] == "default"
    image_agent = agent in ("slotdit", "gt-slots")
    from_camera = image_agent or agent.endswith("-readout")
    assert meta["observation_sizes"] == {TASK: [96, 96] if from_camera else None}
    # ... framed as those frames were (the data's crop; the default squash without a camera)
    assert meta["framings"] == {TASK: "crop" if from_camera else "squash"}
    table = (out / "results.md").read_text()
    assert f"- observations: {TASK} " + ("96x96 (crop framing)" if from_camera else
                                          "no image") in table
    # ... and the options it ran with, its defaults resolved: how image slots were encoded
    settings = meta["agent_settings"][TASK]
    assert settings["sampling_steps"] == 2 and settings["execute"] == 9
    # (the planning agents afresh, the oracle's as their IDM or readout was trained)
    assert settings["encode"] == ({"slotdit": "fresh", "slotdit-readout": "fresh"}.get(
        agent, "recurrent") if from_camera else None)
    assert "- agent settings (" + TASK + "): mode=closed" in table
    used = meta["agent_checkpoints"][TASK]          # the run records the weights it used
    assert set(used) == set(json.loads((checkpoints / INDEX).read_text())["language_table"][agent])
    if "predictor" in used:                        # the sampler's settings left to the checkpoint
        diffusion = json.loads((Path(used["predictor"]["folder"]) / "config.json").read_text()
                               )["diffusion"]
        assert (settings["guidance"], settings["guidance_scale"]) == (
            diffusion["guidance"], diffusion["guidance_scale"]), (settings, diffusion)
    assert used["idm"]["trained_steps"] == 4 and len(used["idm"]["weights_sha256"]) == 16
    from agents.curves import eval_point, parse_point, plot_success

    if "predictor" in used:                        # success against the DiT's training steps
        point = eval_point(out)
        assert point == (4, int(entry["success"]), 1)
        assert parse_point(str(out)) == point and parse_point(f"{out}@9") == (9, *point[1:])
        assert parse_point("13/200@11103") == (11103, 13, 200)   # a result from a table
        for bad in ("13/200", "201/200@5", "a/b@5", "13/200@x"):
            with pytest.raises(ValueError, match="SUCCESSES/EPISODES@STEPS|successes|whole"):
                parse_point(bad)
        png = plot_success({agent: [point, (8, 1, 2)]}, tmp_path / "s.png", {agent: 50.0})
        assert png.stat().st_size > 5000
    else:
        with pytest.raises(ValueError, match="does not record one predictor"):
            eval_point(out)
    seconds = results["aggregated"]["agent_seconds"]
    assert seconds["idm"] > 0 and all(v >= 0 for v in seconds.values())
    import av

    with av.open(str(out / entry["video"])) as video:
        frame = next(video.decode(video=0))
    if image_agent:                  # titles over camera | observed slot masks | predicted masks
        assert frame.height == 96 + HEADER and frame.width > 2 * 96
    elif from_camera:                # titles over camera | the masks of the slots it read
        assert frame.height == 96 + HEADER and 96 + 100 < frame.width < 96 + 200  # a ~122 px panel
    else:
        assert (frame.height, frame.width) == (180, 320)


def test_actions_are_effector_deltas_that_reach_the_joints_through_mink(checkpoints,
                                                                          monkeypatch):
    monkeypatch.setenv(ENV_VAR, str(checkpoints))
    spec = get_task(TASK)
    env = spec.make_env(image_size=None)
    agent = make_agent("slotdit-state", spec, env, 0, {"sampling_steps": "2"})
    ik = env.unwrapped.controller.ik
    solved = []
    original = ik.solve

    def spy(pos, quat, dt):
        solved.append(np.array(pos))
        return original(pos, quat, dt)

    monkeypatch.setattr(ik, "solve", spy)
    obs, info = env.reset(seed=task_episode_seed(0, TASK, 0))
    agent.reset(obs, info)
    solved.clear()                           # reset converged the IK from the home pose
    arm = env.unwrapped.controller.arm
    for _ in range(5):
        target = env.unwrapped.controller.target_xy.copy()
        q_before = ik.q
        action = agent.act(obs)
        assert action.shape == (2,) and np.all(np.abs(action) <= 0.1 + 1e-6)
        obs, *_ = env.step(action)
        # the new target is the old one plus the delta (clipped to the board), solved by mink
        expected = env.unwrapped.task.workspace.clip(target + action)
        assert np.allclose(solved[-1][:2], expected, atol=1e-6)
        q_after = ik.q
        assert not np.allclose(q_before, q_after) or np.allclose(action, 0, atol=1e-4)
        # the servos drove the arm's joints to the IK solution within the 10 Hz step
        joints = env.unwrapped.data.qpos[arm.qpos_adr]
        assert np.allclose(joints, q_after[: len(joints)], atol=0.05)
    assert len(solved) == 5
    env.close()


def test_missing_corrupt_and_wrong_task_checkpoints_give_clear_errors(checkpoints, tmp_path,
                                                                      monkeypatch, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setenv(ENV_VAR, str(empty))
    with pytest.raises(SystemExit) as exc:
        _eval(tmp_path, "slotdit")
    assert exc.value.code == 1 and "no checkpoint index" in capsys.readouterr().err

    broken = tmp_path / "broken"
    shutil.copytree(checkpoints, broken)
    monkeypatch.setenv(ENV_VAR, str(broken))
    weights = broken / "dit_state" / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:100])
    with pytest.raises(SystemExit) as exc:
        _eval(tmp_path, "slotdit-state")
    err = capsys.readouterr().err
    assert exc.value.code == 1 and "cannot be read" in err and "dit_state" in err

    shutil.rmtree(broken / "idm_img")
    with pytest.raises(CheckpointError, match="idm checkpoint .* missing"):
        resolve("slotdit", "language_table", broken)
    with pytest.raises(CheckpointError, match="no checkpoints for agent 'slotdit' on cliport"):
        resolve("slotdit", "cliport", broken)

    manifest = broken / "idm_state" / "manifest.json"
    manifest.write_text(json.dumps({**json.loads(manifest.read_text()), "task": "cliport-seen"}))
    with pytest.raises(CheckpointError, match="trained on 'cliport-seen'.*cannot drive"):
        resolve("slotdit-state", "language_table", broken)


def _copied_config(checkpoints, tmp_path, monkeypatch, folder: str):
    """A copy of the checkpoint folder, in use; the path and contents of ``folder``'s config."""
    other = tmp_path / "other"
    shutil.copytree(checkpoints, other)
    monkeypatch.setenv(ENV_VAR, str(other))
    config = other / folder / "config.json"
    return config, json.loads(config.read_text())


def test_a_readout_of_another_slot_model_is_refused(checkpoints, tmp_path, monkeypatch):
    config, meta = _copied_config(checkpoints, tmp_path, monkeypatch, "readout")
    assert meta["slot_weights_sha256"] == json.loads(
        (checkpoints / "readout" / "config.json").read_text())["slot_weights_sha256"]
    config.write_text(json.dumps({**meta, "slot_weights_sha256": "0" * 16}))
    env = get_task(TASK).make_env(image_size=(96, 96))
    try:
        with pytest.raises(CheckpointError, match="was trained on the slots of .*weights differ"):
            make_agent("slotdit-readout", get_task(TASK), env, seed=0)
    finally:
        env.close()


def test_a_suite_reports_cells_it_cannot_run(checkpoints, tmp_path, monkeypatch):
    from sandbox.evaluate import EvalConfig, evaluate

    monkeypatch.setenv(ENV_VAR, str(checkpoints))
    cfg = EvalConfig(tasks=(TASK, "lt-block4-b2R", "lt-block8-b2b", "cliport-seen"),
                     out=tmp_path / "suite", agent="slotdit-state", episodes=1, max_steps=3,
                     video=False, progress=False, agent_options=(("sampling_steps", "2"),),
                     suite="paper-control")
    res = evaluate(cfg)
    assert res["per_task"][TASK]["episodes"] == 1
    assert res["per_task"]["lt-block4-b2R"]["episodes"] == 1
    assert "no checkpoints for agent 'slotdit-state' on cliport" in \
        res["per_task"]["cliport-seen"]["not_run"]
    # a Block-4 state-slot checkpoint has no slots for Block-8's other blocks: refused up front
    assert "lt-block8-b2b also has ['blue_moon', 'green_cube'" in \
        res["per_task"]["lt-block8-b2b"]["not_run"]
    assert res["metadata"]["agent_checkpoints"]["lt-block4-b2R"]["idm"]["task"] == TASK
    table = (tmp_path / "suite" / "results.md").read_text()
    assert "| cliport-seen | 0 | — | not run:" in table and "paper" in table
    # a cell run with checkpoints trained on another task is marked zero-shot, its own is not
    assert "| lt-block4-b2R \\* | 1 |" in table and f"| {TASK} | 1 |" in table
    assert f"\\* zero-shot: the agent's checkpoints were trained on {TASK}" in table


def test_bad_agent_options_are_named(checkpoints, monkeypatch):
    monkeypatch.setenv(ENV_VAR, str(checkpoints))
    spec = get_task(TASK)
    env = spec.make_env(image_size=None)
    with pytest.raises(ValueError, match="unknown agent options \\['speed'\\]; valid: mode"):
        make_agent("slotdit-state", spec, env, 0, {"speed": "2"})
    agent = make_agent("slotdit-state", spec, env, 0, {"guidance": "text"})
    assert agent.predictor.diffusion.cfg.guidance == "text"
    assert make_agent("slotdit-state", spec, env, 0, {}).predictor.diffusion.cfg.guidance == \
        "history+text"                                       # the checkpoint's, the paper's
    with pytest.raises(ValueError, match="guidance must be one of history\\+text, text"):
        make_agent("slotdit-state", spec, env, 0, {"guidance": "none-at-all"})
    pyramid = make_agent("slotdit-state", spec, env, 0, {"schedule": "pyramid"})
    assert pyramid.predictor.diffusion.cfg.schedule == "pyramid"
    assert agent.predictor.diffusion.cfg.schedule == "full"          # the checkpoint's
    with pytest.raises(ValueError, match="schedule must be one of full, pyramid"):
        make_agent("slotdit-state", spec, env, 0, {"schedule": "causal"})
    assert agent.predictor.device.type == "cpu" and agent.settings()["device"] == "cpu"
    with pytest.raises(ValueError, match="the agent option device must be one of auto, cpu, cuda"):
        make_agent("slotdit-state", spec, env, 0, {"device": "gpu"})
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="device cuda: this torch .* sees no CUDA GPU"):
            make_agent("slotdit-state", spec, env, 0, {"device": "cuda"})
    else:                     # SlotDiT samples on the GPU; the plans come back to the CPU
        on_gpu = make_agent("slotdit-state", spec, env, 0, {"device": "cuda",
                                                            "sampling_steps": "2"})
        obs, info = env.reset(seed=task_episode_seed(0, TASK, 0))
        on_gpu.reset(obs, info)
        assert on_gpu.predictor.device.type == "cuda" and on_gpu.act(obs).shape == (2,)
    env.close()


def _first_plan(env, **options):
    """A ``slotdit-state`` agent (2 DDIM steps, 4 actions a plan, ``options``) after its first
    action on episode 0 of TASK: the agent and its first plan's 4 actions."""
    obs, info = env.reset(seed=task_episode_seed(0, TASK, 0))
    agent = make_agent("slotdit-state", get_task(TASK), env, 0,
                       {"sampling_steps": "2", "execute": "4", **options})
    agent.reset(obs, info)
    return agent, [agent.act(obs)] + agent._queue


def _steps(env, steps, **options):
    """A ``slotdit-state`` agent (2 DDIM steps, ``options``) acting ``steps`` times on episode
    0 of TASK: the agent and its actions (steps, 2)."""
    agent = make_agent("slotdit-state", get_task(TASK), env, 0,
                       {"sampling_steps": "2", **options})
    obs, info = env.reset(seed=task_episode_seed(0, TASK, 0))
    agent.reset(obs, info)
    actions = []
    for _ in range(steps):
        actions.append(agent.act(obs))
        obs, *_ = env.step(actions[-1])
    return agent, np.array(actions)


def test_candidates_act_on_the_medoid_plan(checkpoints, monkeypatch):
    from agents.control.experimental import ExperimentalConfig, medoid

    assert medoid(torch.tensor([[[0.0]], [[1.0]], [[10.0]]])) == 1
    assert medoid(torch.zeros(1, 9, 2)) == 0
    with pytest.raises(ValueError, match="candidates must be at least 1"):
        ExperimentalConfig(candidates=0)
    monkeypatch.setenv(ENV_VAR, str(checkpoints))
    env = get_task(TASK).make_env(image_size=None)
    plans = {}
    for n in (1, 3):
        agent, (first, *rest) = _first_plan(env, candidates=str(n))
        assert len(agent.plans) == 1 and len(rest) == 3
        # the same seed's N candidates, re-sampled: the agent acted on their medoid
        context = torch.stack(agent.slot_history[-1:])
        gen = torch.Generator().manual_seed(0)
        futures = agent.predictor.rollout(context[None].expand(n, *context.shape), 9,
                                          [agent._instruction] * n, None, gen)
        seq = torch.cat([context[-1].expand_as(futures[:, :1]), futures], 1)
        with torch.no_grad():
            actions = agent.idm(torch.stack([seq[:, :-1], seq[:, 1:]], 2).flatten(0, 1))
        actions = actions[:, 0].unflatten(0, (n, -1))[:, :4]
        best = medoid(actions)
        assert torch.equal(agent.plans[0], futures[best])
        expected = np.clip(actions[best, 0].double().numpy(), -0.1, 0.1).astype(np.float32)
        assert np.allclose(first, expected)
        plans[n] = futures
    assert not torch.equal(plans[3][1], plans[3][2])    # the candidates differ
    env.close()


def test_text_selection_acts_on_the_plan_the_instruction_explains_best(checkpoints,
                                                                       monkeypatch):
    from agents.control.experimental import ExperimentalConfig

    with pytest.raises(ValueError, match="select must be one of medoid, text"):
        ExperimentalConfig(select="best")
    monkeypatch.setenv(ENV_VAR, str(checkpoints))
    env = get_task(TASK).make_env(image_size=None)
    agent, (first, *rest) = _first_plan(env, candidates="4", select="text")
    # the same seed's 4 candidates and, on the generator after them, their text evidence
    context = torch.stack(agent.slot_history[-1:])
    gen = torch.Generator().manual_seed(0)
    futures = agent.predictor.rollout(context[None].expand(4, *context.shape), 9,
                                      [agent._instruction] * 4, None, gen)
    evidence = agent.predictor.text_evidence(context[None].expand(4, *context.shape), futures,
                                             [agent._instruction] * 4, gen)
    assert evidence.shape == (4,) and len(set(evidence.tolist())) == 4
    assert torch.equal(agent.plans[0], futures[int(evidence.argmax())])
    env.close()


def test_tracking_acts_from_the_observed_slots_to_the_plans_next(checkpoints, monkeypatch):
    from agents.control.experimental import ExperimentalConfig

    with pytest.raises(ValueError, match="track must be 0 or 1"):
        ExperimentalConfig(track=2)
    monkeypatch.setenv(ENV_VAR, str(checkpoints))
    env = get_task(TASK).make_env(image_size=None)
    runs = {}
    for track in (0, 1):
        runs[track] = _steps(env, 6, track=str(track), execute="4")
        assert len(runs[track][0].plans) == 2 and runs[track][0].plan_starts == [0, 4]
    (plain, a0), (tracked, a1) = runs[0], runs[1]
    assert torch.equal(plain.plans[0], tracked.plans[0])     # the same first plan
    assert np.allclose(a0[0], a1[0])                       # a plan's first action is unchanged
    with torch.no_grad():
        for step in (1, 2, 3, 5):
            start = tracked.plan_starts[-1] if step > 3 else 0
            pair = torch.stack([tracked.slot_history[step], tracked.plans[-1 if step > 3 else 0]
                                [step - start]])[None]
            want = np.clip(tracked.idm(pair)[0, 0].double().numpy(), -0.1, 0.1)
            assert np.allclose(a1[step], want, atol=1e-6)
    assert not np.allclose(a0[1:4], a1[1:4])               # tracking changed the actions
    env.close()


def test_smoothing_averages_the_plans_neighbouring_actions(checkpoints, monkeypatch):
    from agents.control.experimental import ExperimentalConfig, moving_average

    a = torch.arange(5.0).view(1, 5, 1) ** 2                 # 0 1 4 9 16
    assert torch.allclose(moving_average(a, 3)[0, :, 0],
                          torch.tensor([0.5, 5 / 3, 14 / 3, 29 / 3, 12.5]))
    assert torch.equal(moving_average(a, 1), a)
    for bad in (0, 2):
        with pytest.raises(ValueError, match="smooth must be an odd number of steps"):
            ExperimentalConfig(smooth=bad)
    monkeypatch.setenv(ENV_VAR, str(checkpoints))
    env = get_task(TASK).make_env(image_size=None)
    queues = {}
    for width in (1, 5):
        agent, queues[width] = _first_plan(env, smooth=str(width))
        plan = agent.plans[0]
    # the same seed's plan: its 9 IDM actions, averaged over 5 steps, then the first 4 taken
    seq = torch.cat([agent.slot_history[0][None], plan])
    with torch.no_grad():
        raw = agent.idm(torch.stack([seq[:-1], seq[1:]], 1))[:, 0]
    want = moving_average(raw[None].double(), 5)[0, :4].clamp(-0.1, 0.1).numpy()
    assert np.allclose(np.array(queues[5]), want, atol=1e-6)
    assert np.allclose(np.array(queues[1]), raw[:4].clamp(-0.1, 0.1).numpy(), atol=1e-6)
    assert not np.allclose(queues[1], queues[5])
    env.close()


def test_ensembling_averages_the_overlapping_plans_actions_for_each_step(checkpoints,
                                                                         monkeypatch):
    from agents.control.experimental import ExperimentalConfig

    for bad, message in (({"ensemble": 0}, "ensemble must be at least 1"),
                         ({"ensemble_decay": -1.0}, "ensemble_decay must be >= 0"),
                         ({"ensemble": 2, "track": 1}, "needs mode='closed' and track=0"),
                         ({"ensemble": 2, "mode": "open"}, "needs mode='closed' and track=0")):
        with pytest.raises(ValueError, match=message):
            ExperimentalConfig(**bad)
    monkeypatch.setenv(ENV_VAR, str(checkpoints))
    env = get_task(TASK).make_env(image_size=None)
    runs = {}
    for ensemble in (1, 3):
        agent, actions = _steps(env, 7, execute="2", ensemble=str(ensemble),
                                ensemble_decay="0.5")
        assert agent.plan_starts == [0, 2, 4, 6]
        assert all(a.shape == (9, 2) for a in agent.plan_actions)     # the whole horizon kept
        runs[ensemble] = agent, actions
    (plain, a1), (ens, a3) = runs[1], runs[3]
    assert np.allclose(a1[:2], a3[:2], atol=1e-6)       # one plan only covers steps 0 and 1
    for step in range(7):
        covering = [(s, p) for s, p in zip(ens.plan_starts, ens.plan_actions)
                    if s <= step][-3:]                  # the newest 3 plans begun by then
        w = np.exp(-0.5 * np.array([step - s for s, _ in covering]))
        want = sum(wi * p[step - s] for wi, (s, p) in zip(w, covering)) / w.sum()
        assert np.allclose(a3[step], np.clip(want, -0.1, 0.1), atol=1e-6)
    assert not np.allclose(a1[2:], a3[2:])              # the overlap changed the actions
    env.close()


def test_fixed_plan_noise_gives_the_same_plan_for_the_same_observation(checkpoints,
                                                                       monkeypatch):
    from agents.control.experimental import ExperimentalConfig

    with pytest.raises(ValueError, match="plan_noise must be one of fresh, fixed"):
        ExperimentalConfig(plan_noise="warm")
    monkeypatch.setenv(ENV_VAR, str(checkpoints))
    spec = get_task(TASK)
    env = spec.make_env(image_size=None)
    plans = {}
    for noise in ("fresh", "fixed"):
        agent = make_agent("slotdit-state", spec, env, 0,
                           {"sampling_steps": "2", "plan_noise": noise})
        obs, info = env.reset(seed=task_episode_seed(0, TASK, 0))
        agent.reset(obs, info)
        context = torch.stack(agent.slot_history[-1:])
        plans[noise] = [np.array(agent.plan(context)) for _ in range(3)]
    fresh, fixed = plans["fresh"], plans["fixed"]
    assert np.allclose(fresh[0], fixed[0])          # the first plan: the seed's noise either way
    assert all(np.array_equal(fixed[0], p) for p in fixed[1:])
    assert not np.allclose(fresh[0], fresh[1]) and not np.allclose(fresh[1], fresh[2])
    env.close()


def test_fresh_encoding_observes_each_frame_from_the_initial_slots(checkpoints, monkeypatch):
    from agents.control.agent import ControlConfig

    with pytest.raises(ValueError, match="encode must be one of recurrent, fresh, window"):
        ControlConfig(encode="sideways")
    monkeypatch.setenv(ENV_VAR, str(checkpoints))
    spec = get_task(TASK)
    env = spec.make_env(image_size=(96, 96), framing="crop")
    try:
        # by default the planning agent encodes afresh, gt-slots as its IDM's latents were
        # (here: recurrent)
        planner = make_agent("slotdit", spec, env, 0, {"sampling_steps": "2"})
        assert planner.observer.encode == "fresh"
        assert make_agent("gt-slots", spec, env, 0).observer.encode == "recurrent"
        slots = {}
        for mode in ("recurrent", "fresh"):
            agent = make_agent("slotdit", spec, env, 0, {"sampling_steps": "2", "encode": mode})
            assert agent.observer.encode == mode
            obs, info = env.reset(seed=task_episode_seed(0, TASK, 0))
            agent.reset(obs, info)
            obs, *_ = env.step(agent.act(obs))
            agent.act(obs)
            slots[mode] = agent.slot_history[1]
        observer = agent.observer
        gen = torch.Generator().manual_seed(observer.seed)
        with torch.no_grad():
            first, _ = observer.model.encode_step(observer.frame(env.reset(
                seed=task_episode_seed(0, TASK, 0))[0]), None, generator=gen)
            second, _ = observer.model.encode_step(observer.frame(obs), None, generator=gen)
        assert torch.allclose(slots["fresh"], second[0], atol=1e-6)  # the first frame's slots unused
        assert not torch.allclose(slots["recurrent"], second[0], atol=1e-3)
        with pytest.raises(ValueError, match="applies to image slots"):
            make_agent("slotdit-state", spec, env, 0, {"encode": "fresh"})
    finally:
        env.close()


def test_window_encoding_encodes_the_newest_frames_as_one_clip(checkpoints, monkeypatch):
    from agents.control.observers import peek

    monkeypatch.setenv(ENV_VAR, str(checkpoints))
    spec = get_task(TASK)
    env = spec.make_env(image_size=(96, 96), framing="crop")
    try:
        with pytest.raises(ValueError, match="the encoding window must be at least 1 frame"):
            make_agent("slotdit", spec, env, 0, {"encode": "window", "encode_window": "0"})
        agent = make_agent("slotdit", spec, env, 0, {"sampling_steps": "2", "encode": "window",
                                                     "encode_window": "2"})
        observer = agent.observer
        assert (observer.encode, observer.window) == ("window", 2)
        assert agent.settings()["encode"] == "window" and agent.settings()["encode_window"] == 2
        frames = [env.reset(seed=task_episode_seed(0, TASK, 0))[0]]
        for _ in range(3):
            frames.append(env.step(np.array([0.02, 0.0], np.float32))[0])
        observer.reset(frames[0], {})
        observer.observe(frames[1])
        # a look-ahead leaves the window as it was
        peek(observer, frames[2:])
        state = observer.generator.get_state()
        got = observer.observe(frames[2])
        gen = torch.Generator()
        gen.set_state(state)
        clip = torch.cat([observer.frame(f) for f in frames[1:3]])[None]
        with torch.no_grad():
            want = observer.model.encode(clip, generator=gen)[0, -1]
        assert torch.allclose(got, want, atol=1e-5)          # frames 1-2, afresh at frame 1
        # frame 3's window drops frame 1: afresh at frame 2, whatever came before
        state = observer.generator.get_state()
        got = observer.observe(frames[3])
        gen.set_state(state)
        clip = torch.cat([observer.frame(f) for f in frames[2:4]])[None]
        with torch.no_grad():
            assert torch.allclose(got, observer.model.encode(clip, generator=gen)[0, -1],
                                  atol=1e-5)
    finally:
        env.close()


def test_a_predictor_and_idm_of_other_encodings_are_refused(checkpoints, tmp_path, monkeypatch):
    config, meta = _copied_config(checkpoints, tmp_path, monkeypatch, "idm_img")
    assert meta["latents"]["encoding"] == "recurrent"
    meta["latents"]["encoding"] = "fresh"
    config.write_text(json.dumps(meta))
    env = get_task(TASK).make_env(image_size=(96, 96), framing="crop")
    try:
        with pytest.raises(CheckpointError, match="encoding: 'recurrent' vs 'fresh'"):
            make_agent("slotdit", get_task(TASK), env, seed=0)
        # gt-slots has no predictor: it observes as its IDM's latents were encoded
        assert make_agent("gt-slots", get_task(TASK), env, seed=0).observer.encode == "fresh"
    finally:
        env.close()


def test_the_papers_loop_runs_unless_an_experimental_option_is_given(checkpoints, monkeypatch):
    from agents.control.agent import SlotDiTAgent
    from agents.control.experimental import ExperimentalSlotDiTAgent

    monkeypatch.setenv(ENV_VAR, str(checkpoints))
    task = get_task(TASK)
    env = task.make_env(image_size=None)
    try:
        plain = make_agent("slotdit-state", task, env, 0, {"execute": "3"})
        tried = make_agent("slotdit-state", task, env, 0, {"candidates": "2"})
        assert type(plain) is SlotDiTAgent and type(tried) is ExperimentalSlotDiTAgent
        assert "candidates" not in plain.settings() and plain.settings()["execute"] == 3
        assert tried.settings()["candidates"] == 2
        with pytest.raises(ValueError, match="experimental planning options"):
            make_agent("gt-slots-state", task, env, 0, {"smooth": "3"})
    finally:
        env.close()
