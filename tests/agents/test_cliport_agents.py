"""The SlotDiT agents on CLIPort (open loop) with privileged state slots: the slot layout (no
hint of which objects the instruction means), the env's observer reproducing the dataset's
slots, strided latents for the predictor, and both agents end to end through ``sandbox eval``
with real (tiny) trained checkpoints (the look-ahead's snapshot and restore is tested with the
registry's replicas)."""

import json

import numpy as np
import pytest
import torch

from agents import cliport_state
from agents.checkpoint import ENV_VAR, INDEX
from agents.control.observers import CLIPortStateObserver
from agents.idm.model import IDMConfig
from agents.idm.train import train_idm
from agents.ship import ship
from agents.slotdit.diffusion import DiffusionConfig
from agents.slotdit.model import DiTConfig
from agents.slotdit.train import TrainConfig, train_slotdit
from agents.state_slots import state_slots
from sandbox import cli
from sandbox.dataset.reader import SandboxDataset
from sandbox.registry import get_task

TASK = "cliport-seen"


@pytest.fixture(scope="module")
def cliport_dataset(tmp_path_factory):
    from sandbox.dataset.generator import GenerateConfig, generate

    root = tmp_path_factory.mktemp("cliport") / "data"
    generate(GenerateConfig(task=TASK, out=root, episodes=3, image_size=(32, 32),
                            shard_attempts=3, progress=False))
    return root


def test_state_slots_name_objects_by_kind_and_colour_in_position_order(cliport_dataset):
    data = SandboxDataset(cliport_dataset)
    lat = state_slots(cliport_dataset, progress=False)
    assert lat.spec["layout"] == "cliport" and lat.spec["slot_dim"] == cliport_state.SLOT_DIM
    for e in range(data.num_episodes):
        names, info = data.objects(e), data.object_info(e)
        first = lat.slots[lat.episode(e)][0].numpy()
        n = len(names)
        xy = first[:n, :2] * np.array(cliport_state.SCALE[:2]) + cliport_state.CENTRE[:2]
        assert np.all(np.diff(xy[:, 0]) >= -1e-6)            # sorted by initial x
        # the dataset lists the target bowl first; the slots do not keep that order
        order = cliport_state.slot_order(data.object_states(e)[0, :, :2])
        kinds = [info[names[i]]["kind"] for i in order]
        assert [("block", "bowl")[int(s[4])] for s in first[:n]] == kinds
        assert first[n, 5] == 1.0 and not first[n + 1:].any()  # the tip, then empty slots
        target = names.index(next(k for k in names if "block_target" in k))
        slot = int(np.flatnonzero(order == target)[0])
        colour = info[names[target]]["color"]
        assert np.allclose(first[slot, 6:], cliport_state.COLORS[colour])


def test_the_envs_observer_gives_the_datasets_slots(cliport_dataset):
    data = SandboxDataset(cliport_dataset)
    lat = state_slots(cliport_dataset, progress=False)
    env = get_task("cliport-seen-train").make_env(image_size=None)
    try:
        obs, info = env.reset(seed=data.seed(0))
        observer = CLIPortStateObserver(lat.spec["num_slots"])
        slots = observer.reset(obs, info)
    finally:
        env.close()
    assert torch.allclose(slots, lat.slots[lat.episode(0)][0], atol=1e-5)


def test_strided_latents_keep_every_kth_frame_and_the_last(cliport_dataset):
    lat = state_slots(cliport_dataset, progress=False)
    sub = lat.strided(4)
    assert sub.spec["frame_stride"] == 4 and sub.num_episodes == lat.num_episodes
    for e in range(lat.num_episodes):
        full, part = lat.slots[lat.episode(e)], sub.slots[sub.episode(e)]
        keep = sorted(set(range(0, len(full), 4)) | {len(full) - 1})
        assert torch.equal(part, full[keep])
    with pytest.raises(ValueError, match="at least 1"):
        lat.strided(0)


def test_rest_frames_repeat_the_settled_scene_so_every_episode_gives_windows(cliport_dataset):
    from agents.slotdit.train import training_windows

    sub = state_slots(cliport_dataset, progress=False).strided(6)
    rest = sub.rested(9)
    assert rest.spec["rest_frames"] == 9 and rest.spec["frame_stride"] == 6
    for e in range(sub.num_episodes):
        mine, theirs = rest.slots[rest.episode(e)], sub.slots[sub.episode(e)]
        assert torch.equal(mine[:len(theirs)], theirs)
        assert torch.equal(mine[len(theirs):], theirs[-1:].expand(9, -1, -1))
        assert torch.equal(rest.actions[rest.episode(e)][-1], sub.actions[sub.episode(e)][-1])
    # a window of 10 now starts at every strided frame, the last pick-and-place's too
    assert len(training_windows(rest, 10)) == len(sub.slots)
    with pytest.raises(ValueError, match="at least 0"):
        sub.rested(-1)


@pytest.fixture(scope="module")
def cliport_checkpoints(cliport_dataset, tmp_path_factory):
    torch.manual_seed(0)
    work = tmp_path_factory.mktemp("cliport-runs")
    root = tmp_path_factory.mktemp("cliport-checkpoints")
    lat = state_slots(cliport_dataset, progress=False)
    full = lat.save(work / "state.safetensors")
    strided = lat.strided(4).save(work / "state-s4.safetensors")
    train_slotdit(strided, work / "dit", DiTConfig(preset="tiny", hidden=32, depth=1, heads=2,
                                                   window=4),
                  DiffusionConfig(window=4, history=2, sampling_steps=2),
                  TrainConfig(steps=4, batch_size=4, val_episodes=2, val_sampling_steps=2,
                              warmup_steps=1), val_every=4, ckpt_every=4, progress=False)
    train_idm(full, work / "idm", IDMConfig(width=32, depth=1, heads=2, mlp=64), steps=4,
              batch_size=4, val_every=4, progress=False)
    for run in ("dit", "idm"):
        ship(work / run, root / run, ["(test)"], {})
    (root / INDEX).write_text(json.dumps({"cliport": {
        "slotdit-state": {"predictor": "dit", "idm": "idm"},
        "gt-slots-state": {"idm": "idm"}}}))
    return root


@pytest.mark.parametrize("agent", ["slotdit-state", "gt-slots-state"])
def test_each_state_agent_runs_a_cliport_episode_through_the_cli(agent, cliport_checkpoints,
                                                                 tmp_path, monkeypatch):
    monkeypatch.setenv(ENV_VAR, str(cliport_checkpoints))
    out = tmp_path / agent
    code = cli.main(["eval", "--task", TASK, "--agent", agent, "--episodes", "1", "--out",
                     str(out), "--no-progress", "--no-video", "--agent-option",
                     "sampling_steps=2"])
    assert code == 0
    (entry,) = json.loads((out / "results.json").read_text())["per_episode"]
    assert entry["steps"] >= 1


def test_a_strided_predictor_covers_the_horizon_and_refuses_closed_loop(cliport_checkpoints,
                                                                       monkeypatch):
    from agents.control.factories import make_slotdit_state_agent

    monkeypatch.setenv(ENV_VAR, str(cliport_checkpoints))
    env = get_task(TASK).make_env(image_size=None)
    try:
        agent = make_slotdit_state_agent(env, 0, sampling_steps=2)
        assert agent.generated == 13                        # ceil(50 / 4)
        obs, info = env.reset(seed=0)
        agent.reset(obs, info)
        action = agent.act(obs)
        assert action.shape == (6,) and agent.plans[-1].shape[0] == 13
        with pytest.raises(ValueError, match="every 4th frame"):
            make_slotdit_state_agent(env, 0, mode="closed", horizon=9, execute=9)
    finally:
        env.close()


def test_checkpoints_trained_on_another_split_of_the_task_are_not_zero_shot():
    from sandbox.evaluate import trained_elsewhere

    trained = {"idm": {"task": "cliport-seen-train"}}
    meta = {"agent_checkpoints": {"cliport-seen": trained, "cliport-seen-val": trained,
                                  "cliport-unseen": trained}}
    assert trained_elsewhere(meta) == {"cliport-unseen": "cliport-seen-train"}


def test_encode_latents_strides_and_rests_through_the_cli(cliport_dataset, tmp_path):
    from agents.__main__ import main
    from agents.latents import Latents

    out = tmp_path / "s6r9.safetensors"
    assert main(["encode-latents", "--data", str(cliport_dataset), "--state", "--frame-stride",
                 "6", "--rest-frames", "9", "--out", str(out), "--no-malloc-tuning"]) == 0
    lat = Latents.load(out)
    want = state_slots(cliport_dataset, progress=False).strided(6).rested(9)
    assert torch.equal(lat.slots, want.slots) and lat.spec["rest_frames"] == 9
    with pytest.raises(SystemExit, match="--rest-frames at least 0"):
        main(["encode-latents", "--data", str(cliport_dataset), "--state", "--rest-frames",
              "-2", "--out", str(tmp_path / "bad.safetensors"), "--no-malloc-tuning"])
    assert not (tmp_path / "bad.safetensors").exists()


def test_the_open_loop_agent_refuses_an_idm_that_reads_another_reach(cliport_dataset,
                                                                     cliport_checkpoints,
                                                                     tmp_path):
    """An IDM of (first, N frames later) pairs reads only plans whose last frame is N ahead:
    generated sets times the predictor's frame stride (4 here)."""
    from agents.control.agent import ControlConfig, SlotDiTAgent
    from agents.idm.train import load_idm
    from agents.slotdit.predictor import load_predictor

    full = state_slots(cliport_dataset, progress=False).save(tmp_path / "state.safetensors")
    train_idm(full, tmp_path / "idm8", IDMConfig(width=32, depth=1, heads=2, mlp=64), steps=2,
              batch_size=4, val_every=2, progress=False, pairs="first_ahead", ahead=8)
    idm, pred = load_idm(tmp_path / "idm8"), load_predictor(cliport_checkpoints / "dit")
    observer = CLIPortStateObserver(pred.spec["num_slots"])
    for horizon in (5, 8):                    # 2 sets of every 4th frame: 8 ahead
        agent = SlotDiTAgent(observer, pred, idm, None, 0,
                             ControlConfig(mode="open", horizon=horizon, execute=1))
        assert agent.generated == 2
    with pytest.raises(ValueError, match="the IDM reads frames 8 apart; this plan's last frame "
                                         "is 12 ahead"):
        SlotDiTAgent(observer, pred, idm, None, 0,
                     ControlConfig(mode="open", horizon=9, execute=1))
    from agents.control.gt_slots import GTSlotsAgent

    env = get_task(TASK).make_env(image_size=None)
    try:
        with pytest.raises(ValueError, match="gt-slots reads \\(current, settled\\) pairs"):
            GTSlotsAgent(env, observer, idm, None, 0, ControlConfig(mode="open", horizon=8,
                                                                    execute=1))
    finally:
        env.close()
