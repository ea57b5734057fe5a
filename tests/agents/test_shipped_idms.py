"""The shipped state-slot IDMs on fresh episodes they never saw (the test split's seeds): each
reads the actions from two frames of true state slots far better than its training actions'
mean does. Real trained weights from ``assets/checkpoints``, real generated episodes."""

import pytest

from agents.checkpoint import SHIPPED, read_config
from agents.idm.train import evaluate, load_idm
from agents.latents import Latents
from agents.state_slots import state_slots
from sandbox.dataset.generator import GenerateConfig, generate


@pytest.mark.parametrize("task, checkpoint, pairs, bound", [
    ("lt-block4-b2b", "idm_lt_block4_state", "consecutive", 0.05),
    ("cliport-seen", "idm_cliport_state", "first_last", 0.3),
    # SlotDiT's CLIPort IDM: (first, the plan's last frame 54 later)
    ("cliport-seen", "idm_cliport_state_a54", "first_ahead", 0.3),
])
def test_a_shipped_state_idm_beats_the_mean_action_on_new_episodes(task, checkpoint, pairs,
                                                                    bound, tmp_path):
    folder = SHIPPED / checkpoint
    idm = load_idm(folder).eval()
    meta = read_config(folder, "idm")
    spec = meta["latents"]
    assert meta.get("pairs", "consecutive") == pairs
    root = tmp_path / "data"
    generate(GenerateConfig(task=task, out=root, episodes=4, split="test", image_size=(32, 32),
                            shard_attempts=4, progress=False))
    lat: Latents = state_slots(root, names=spec.get("names"), num_slots=spec["num_slots"],
                               progress=False)
    assert lat.spec["slot_dim"] == spec["slot_dim"]
    res = evaluate(idm, lat, idm.action_mean, pairs, ahead=meta.get("ahead"))
    assert res["transitions"] >= 4
    assert res["ratio"] < bound, res
