"""``eval-plans``: the shipped state-slot SlotDiT's plans, read by the shipped IDM, point where
the oracle pushed on fresh test-split episodes (far above the 45-degree cone's chance), and
checkpoints of different slot layouts are refused with both layouts named. The DiT's text
evidence (a diffusion classifier) prefers each episode's own instruction for its true future."""

import json

import pytest

from agents.__main__ import main
from agents.checkpoint import CheckpointError, resolve
from agents.control.plan_quality import (
    frame_rows,
    instruction_preference,
    score_plans,
    start_frames,
)
from agents.idm.train import load_idm
from agents.latents import Latents
from agents.slotdit.predictor import load_predictor
from agents.state_slots import state_slots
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


def _eval_plans(latents, out, *extra):
    """``eval-plans`` of the shipped state DiT and IDM on ``latents``: the scores it wrote."""
    assert main(["eval-plans", "--predictor", str(STATE["predictor"]), "--idm",
                 str(STATE["idm"]), "--latents", str(latents), "--json", str(out), *extra]) == 0
    return json.loads(out.read_text())


def test_shipped_state_plans_point_where_the_oracle_pushed(fresh_state, tmp_path):
    scores = _eval_plans(fresh_state, tmp_path / "plans.json", "--samples", "4",
                         "--guidance", "text")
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
    assert start_frames(Lat(), 9, 9, episodes=1) == [(0, 0)]     # the first episode only
    assert start_frames(Lat(), 9, 9, episodes=5) == start_frames(Lat(), 9, 9)


def test_the_first_episodes_only_are_scored(fresh_state, tmp_path):
    scores = _eval_plans(fresh_state, tmp_path / "plans.json", "--samples", "1",
                         "--episodes", "2")
    assert scores["episodes"] <= 2 and scores["first_episodes"] == 2
    lat = Latents.load(fresh_state)
    assert scores["starts"] == len(start_frames(lat, 9, 9, 2)) < len(start_frames(lat, 9, 9))
    with pytest.raises(SystemExit, match="episodes must be >= 1"):
        main(["eval-plans", "--predictor", str(STATE["predictor"]), "--idm",
              str(STATE["idm"]), "--latents", str(fresh_state), "--episodes", "0"])


def test_other_slot_layouts_are_refused(fresh_state):
    image = resolve("slotdit", "language_table")
    with pytest.raises(CheckpointError, match="different \\(slots, slot dim\\)"):
        score_plans(load_predictor(image["predictor"], 2), load_idm(STATE["idm"]),
                    Latents.load(fresh_state), samples=1)


def test_text_evidence_prefers_the_episodes_own_instruction(fresh_state):
    predictor = load_predictor(STATE["predictor"], 2)
    lat = Latents.load(fresh_state)
    scores = instruction_preference(predictor, lat, every=3)
    assert scores["compared"] >= 5 and scores["own_higher"] >= 0.8
    assert scores["mean_own"] > scores["mean_other"]
    assert instruction_preference(predictor, lat, every=3) == scores   # seeded: the same draws


def test_text_evidence_draws_its_noise_whatever_the_words(fresh_state):
    # what instruction_preference's comparison rests on: one seed, one noise draw, so a window
    # whose words are unchanged keeps its score exactly when another window's words change
    import torch

    predictor = load_predictor(STATE["predictor"], 2)
    lat = Latents.load(fresh_state)
    true = lat.slots[frame_rows(lat, start_frames(lat, 9, 3), 10)]
    words = [lat.instructions[0]] * len(true)
    other = next(w for w in lat.instructions if w != words[0])

    def evidence(w):
        return predictor.text_evidence(true[:, :1], true[:, 1:], w,
                                       torch.Generator().manual_seed(0))

    first, changed = evidence(words), evidence([other] + words[1:])
    assert torch.equal(first[1:], changed[1:])
    assert not torch.equal(first[:1], changed[:1])


def test_candidates_are_picked_and_the_best_pick_bounds_them(fresh_state, tmp_path):
    scores = {}
    for select in ("medoid", "text"):
        scores[select] = _eval_plans(fresh_state, tmp_path / f"{select}.json", "--samples",
                                     "1", "--candidates", "3", "--select", select)
        assert scores[select]["candidates"] == 3 and scores[select]["select"] == select
        assert scores[select]["best_of_candidates"] <= scores[select]["plan"]
    # the same candidates (one seed), so the same best one, whichever is acted on
    assert scores["medoid"]["best_of_candidates"] == scores["text"]["best_of_candidates"]
    with pytest.raises(ValueError, match="select one of medoid, text"):
        score_plans(load_predictor(STATE["predictor"], 2), load_idm(STATE["idm"]),
                    Latents.load(fresh_state), samples=1, candidates=2, select="best")
