"""``eval-plans`` on CLIPort: plans judged by the task's own question. On fresh val-split oracle
episodes the true future always puts a block of the instruction's colour into a bowl of its
colour, the oracle's own pick + place does too, 'nothing moves' is ``nothing_moved``, and
hand-made moves of a real scene land in the failure classes they should; the shipped state
DiT's denoising error reads the block colour of its caption (a caption naming another block's
colour explains the true future worse)."""

import json

import numpy as np
import pytest
import torch

from agents import cliport_state
from agents.__main__ import main
from agents.checkpoint import CheckpointError, resolve
from agents.control.cliport_plan_quality import (
    action_outcome,
    caption_errors,
    captions,
    instruction_colours,
    plan_outcome,
    plan_starts,
    positions,
    scene,
)
from agents.idm.train import load_idm
from agents.latents import Latents
from agents.slotdit.predictor import load_predictor
from sandbox.dataset.generator import GenerateConfig, generate

STATE = resolve("slotdit-state", "cliport")


@pytest.fixture(scope="module")
def val_latents(tmp_path_factory):
    """Every-frame state latents of 4 fresh val-split cliport-seen oracle episodes, laid out
    for the shipped checkpoints' 13 slots."""
    root = tmp_path_factory.mktemp("cliport") / "val"
    generate(GenerateConfig(task="cliport-seen", out=root, episodes=4, split="val",
                            image_size=(32, 32), shard_attempts=4, progress=False))
    path = root.parent / "val-state.safetensors"
    cliport_state.state_slots(root, num_slots=13, progress=False).save(path)
    return path


def _moved(frame: np.ndarray, slot: int, to_xy) -> np.ndarray:
    """``frame`` with slot ``slot`` moved to ``to_xy`` (metres)."""
    out = frame.copy()
    scale, centre = np.array(cliport_state.SCALE[:2]), np.array(cliport_state.CENTRE[:2])
    out[slot, :2] = (np.asarray(to_xy) - centre) / scale
    return out


def test_true_futures_succeed_and_nothing_moving_is_no_object_moved(val_latents, tmp_path):
    out = tmp_path / "plans.json"
    assert main(["eval-plans", "--predictor", str(STATE["predictor"]), "--idm",
                 str(STATE["idm"]), "--latents", str(val_latents), "--episodes", "2",
                 "--samples", "1", "--sampling-steps", "4", "--json", str(out)]) == 0
    scores = json.loads(out.read_text())
    assert scores["generated"] * scores["frame_stride"] == scores["idm_ahead"] == 54
    assert scores["true"]["plan"]["success"] == 1.0
    assert scores["static"]["plan"]["nothing_moved"] == 1.0
    assert scores["own"]["follows"]["plan"]["n"] == scores["starts"] >= 2
    shares = scores["own"]["follows"]["action"]
    assert abs(sum(v for k, v in shares.items() if k != "n") - 1.0) < 1e-3


def test_each_failure_class_on_a_real_scene(val_latents):
    lat = Latents.load(val_latents)
    e, t = plan_starts(lat)[0]
    start = lat.slots[int(lat.offsets[e]) + t].numpy()
    text = lat.instructions[e]
    kinds, colours = scene(start)
    block, bowl = instruction_colours(text)
    xy = positions(start)
    target = next(i for i, (k, c) in enumerate(zip(kinds, colours)) if (k, c) == ("block", block))
    goal = next(i for i, (k, c) in enumerate(zip(kinds, colours)) if (k, c) == ("bowl", bowl))
    other_block = next((i for i, (k, c) in enumerate(zip(kinds, colours))
                        if k == "block" and c != block), None)
    judge = lambda final: plan_outcome(kinds, colours, start, final, text)
    assert judge(start) == "nothing_moved"
    assert judge(_moved(start, target, xy[goal] + 0.01)) == "success"
    assert judge(_moved(start, target, xy[goal] + 0.07)) == "positions_off"
    if other_block is not None:
        assert judge(_moved(start, other_block, xy[goal])) == "wrong_block"
    pick = np.r_[xy[target], 0.04, xy[goal], 0.05]
    assert action_outcome(kinds, colours, start, pick, text) == "success"
    assert action_outcome(kinds, colours, start, np.r_[xy[goal] + 0.3, 0.04, xy[goal], 0.05],
                          text) in ("nothing_moved", "wrong_block")
    swapped = captions("swap", [text], [(kinds, colours)])[0]
    assert instruction_colours(swapped) == (bowl, block)
    for variant, index in (("bowl", 1), ("block", 0)):
        new = captions(variant, [text], [(kinds, colours)])[0]
        if new is not None:      # the scene's other bowl / block colour, the rest kept
            assert instruction_colours(new)[index] != (block, bowl)[index]
            assert instruction_colours(new)[1 - index] == (block, bowl)[1 - index]


def test_the_shipped_dit_reads_the_block_colour_of_its_caption(val_latents):
    torch.manual_seed(0)
    scores = caption_errors(load_predictor(STATE["predictor"]), load_idm(STATE["idm"]),
                            Latents.load(val_latents), variants=("block",))
    assert scores["windows"] >= 4
    assert scores["block"]["own_lower"] >= 0.75
    assert scores["own"]["v_mse"] < scores["block"]["v_mse"]


def test_strided_latents_are_refused(val_latents):
    with pytest.raises(CheckpointError, match="every-frame"):
        plan_starts(Latents.load(val_latents).strided(6))
