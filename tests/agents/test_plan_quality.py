"""``eval-plans``: the shipped state-slot SlotDiT's plans, read by the shipped IDM, point where
the oracle pushed on fresh test-split episodes (far above the 45-degree cone's chance), and
checkpoints of different slot layouts are refused with both layouts named."""

import json

import pytest

from agents.__main__ import main
from agents.checkpoint import CheckpointError
from agents.control.checkpoints import resolve
from agents.control.plan_quality import score_plans, start_frames
from agents.idm.train import load_idm
from agents.slotdit.latents import Latents, state_slots
from agents.slotdit.train import load_predictor
from sandbox.dataset.generator import GenerateConfig, generate

STATE = resolve("slotdit-state", "language_table")


@pytest.fixture(scope="module")
def fresh_state(tmp_path_factory):
    root = tmp_path_factory.mktemp("data") / "lt"
    generate(GenerateConfig(task="lt-block4-b2b", out=root, episodes=5, split="test",
                            image_size=(32, 32), shard_attempts=5, progress=False))
    spec = json.loads((STATE["idm"] / "config.json").read_text())["latents"]
    path = root.parent / "state.safetensors"
    state_slots(root, names=spec["names"], num_slots=spec["num_slots"],
                progress=False).save(path)
    return path


def test_shipped_state_plans_point_where_the_oracle_pushed(fresh_state, tmp_path):
    out = tmp_path / "plans.json"
    assert main(["eval-plans", "--predictor", str(STATE["predictor"]), "--idm",
                 str(STATE["idm"]), "--latents", str(fresh_state), "--samples", "4",
                 "--guidance", "text", "--json", str(out)]) == 0
    scores = json.loads(out.read_text())
    assert scores["starts"] >= 5 and scores["samples"] == 4
    assert scores["true_slots"] < 0.05          # the IDM on the true future: near exact
    assert scores["plan"] < 0.9                 # better than always pushing the mean delta
    assert scores["direction"] > 0.6            # chance for a 45-degree cone is 0.25
    assert 0.3 < scores["magnitude"] < 1.5
    assert len(scores["step_cosine"]) == len(scores["true_step_cosine"]) == 9
    assert min(scores["true_step_cosine"]) > 0.9    # each true step read the oracle's way
    assert sum(scores["step_cosine"][:3]) / 3 > 0.4  # a plan's first steps point its way
    assert scores["guidance"] == "text"


def test_start_frames_leave_a_full_horizon():
    class Lat:
        num_episodes = 2

        def length(self, e):
            return (10, 25)[e]
    assert start_frames(Lat(), 9, 9) == [(0, 0), (1, 0), (1, 9)]


def test_other_slot_layouts_are_refused(fresh_state):
    image = resolve("slotdit", "language_table")
    with pytest.raises(CheckpointError, match="different \\(slots, slot dim\\)"):
        score_plans(load_predictor(image["predictor"], 2), load_idm(STATE["idm"]),
                    Latents.load(fresh_state), samples=1)
