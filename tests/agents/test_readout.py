"""The object-state readout of image slots: it learns where objects are from the slots of the
shipped slot model (held-out error far below guessing the board's centre), the shipped readout
finds the blocks and the effector of fresh test-split episodes to about a centimetre, and its
state slots have exactly the layout the state-slot agents read from the privileged state.
Real generated episodes, the real shipped slot model and readout."""

import numpy as np
import pytest
import torch

from agents.checkpoint import SHIPPED, framing, resolve
from agents.control.observers import ImageObserver, ReadoutObserver, StateObserver
from agents.readout.model import ReadoutConfig, StateReadout, load_readout, to_state_slots
from agents.readout.train import evaluate, paired, train_readout
from agents.slots.encode import encode_slots
from agents.slots.train import load_model
from agents.state_slots import STATE_SCALE, state_slots
from sandbox.dataset.generator import GenerateConfig, generate
from sandbox.registry import get_task

# the slot model and readout the shipped slotdit-readout agent uses
_AGENT = resolve("slotdit-readout", "language_table", SHIPPED)
SLOTS, READOUT = _AGENT["slots"], _AGENT["readout"]


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    """Image-slot and state latents of 16 new test-split episodes at the slot model's 224x224,
    framed as its training frames were."""
    work = tmp_path_factory.mktemp("readout")
    root = work / "data"
    generate(GenerateConfig(task="lt-block4-b2b", out=root, episodes=16, split="test",
                            image_size=(224, 224), framing=framing(SLOTS), shard_attempts=4,
                            progress=False))
    model = load_model(SLOTS)
    img = encode_slots(model, root, str(SLOTS), progress=False)
    st = state_slots(root, names=list(load_readout(READOUT)[0].cfg.names), progress=False)
    return work, img, st


def _save_pair(work, img, st, episodes, name):
    return (img.split(episodes).save(work / f"{name}-slots.safetensors"),
            st.split(episodes).save(work / f"{name}-state.safetensors"))


def test_a_readout_learns_where_objects_are_from_the_slots(fresh):
    work, img, st = fresh
    train = _save_pair(work, img, st, list(range(12)), "train")
    val = _save_pair(work, img, st, [12, 13, 14, 15], "val")
    untrained = evaluate(StateReadout(ReadoutConfig(slot_dim=64, names=tuple(st.spec["names"]))),
                         *paired(*val))
    res = train_readout(*train, work / "run", *val, steps=300, val_every=150, progress=False)
    assert (work / "run" / "val.csv").read_text().count("\n") == 3   # header + 2 validations
    # the set loss fits its 12 episodes: each object's slot is found and placed, far nearer
    # than an untrained head does (300 steps: 3.6 cm for the blocks, 0.8 cm the effector)
    fit = evaluate(load_readout(work / "run")[0], *paired(*train))
    before = evaluate(StateReadout(ReadoutConfig(slot_dim=64, names=tuple(st.spec["names"]))),
                      *paired(*train))
    assert fit["block_cm_median"] < 0.3 * before["block_cm_median"], (fit, before)
    assert fit["effector_cm_median"] < 0.2 * before["effector_cm_median"], (fit, before)
    # on 4 other episodes the effector (seen in many places) is found far better than by an
    # untrained head; 48 block placements are too few to generalise from (held out: about the
    # centre guess's error), so the blocks' generalisation is tested on the shipped readout
    assert res["effector_cm_median"] < 0.3 * untrained["effector_cm_median"], (res, untrained)
    # the run resumes where it stopped when asked for more steps
    more = train_readout(*train, work / "run", *val, steps=450, val_every=150, progress=False)
    steps = [int(line.split(",")[0]) for line in
             (work / "run" / "val.csv").read_text().splitlines()[1:]]
    assert more["step"] == 450 and steps == [150, 300, 450]


def test_a_deadline_stop_records_the_validation_of_the_weights_it_saves(fresh, stepping_clock):
    """``max_minutes`` may stop training between two validations (here, by ``stepping_clock``,
    after step 3); the checkpoint then records a validation of its own weights, not the last one
    measured before them."""
    work, img, st = fresh
    train = _save_pair(work, img, st, list(range(12)), "train")
    val = _save_pair(work, img, st, [12, 13, 14, 15], "val")
    res = train_readout(*train, work / "deadline", *val, steps=50, val_every=2,
                        max_minutes=8 / 60, progress=False)
    assert 2 < res["step"] < 50 and res["step"] % 2 == 1, res   # stopped between validations
    readout, meta = load_readout(work / "deadline")
    assert meta["steps"] == res["step"]
    now = evaluate(readout, *paired(*val))
    assert meta["validation"]["block_cm_mean"] == pytest.approx(now["block_cm_mean"], rel=1e-6)


def test_the_shipped_readout_finds_objects_on_new_episodes(fresh):
    _, img, st = fresh
    readout, meta = load_readout(READOUT)
    res = evaluate(readout, img, st)
    # measured 0.3 cm (blocks) and 0.4 cm (effector) median on the validation split
    assert res["block_cm_median"] < 1.0 and res["effector_cm_median"] < 1.5, res
    assert res["block_within_1cm"] > 0.75, res
    from agents.checkpoint import weights_digest

    assert meta["slot_weights_sha256"] == weights_digest(SLOTS)


def test_readout_state_slots_have_the_privileged_layout():
    """On one real camera frame: the readout observer's state slots carry the same names in the
    same rows as the privileged observer's, with positions within 2 cm."""
    spec = get_task("lt-block4-b2b")
    env = spec.make_env(image_size=(224, 224), framing=framing(SLOTS))
    readout, _ = load_readout(READOUT)
    names = list(readout.cfg.names)
    try:
        obs, info = env.reset(seed=123)
        true = StateObserver(names, 5).reset(obs, info).numpy()
        image = ImageObserver(load_model(SLOTS), (224, 224), seed=0)
        read = ReadoutObserver(image, readout, 5).reset(obs, info).numpy()
    finally:
        env.close()
    assert read.shape == true.shape == (5, 4 + len(names))
    np.testing.assert_array_equal(read[:, 4:], true[:, 4:])          # one-hot names, row order
    metres = (read[:, :2] - true[:, :2]) * np.array(STATE_SCALE)
    assert np.abs(metres).max() < 0.02, metres
    np.testing.assert_allclose(np.hypot(read[:4, 2], read[:4, 3]), 1.0, atol=1e-6)  # unit yaw
    assert np.all(read[4, 2:4] == 0)                                  # the effector: no yaw


def test_bad_readout_inputs_name_the_problem(fresh, tmp_path):
    work, img, st = fresh
    readout, _ = load_readout(READOUT)
    slots = img.slots[0]
    with pytest.raises(ValueError, match=r"objects \['purple_ring'\] are not among"):
        to_state_slots(readout, slots, ["purple_ring"], 5)
    with pytest.raises(ValueError, match="5 objects .* only 3 slots"):
        to_state_slots(readout, slots[:3], names_without_effector(readout), 5)
    a = img.split([0]).save(tmp_path / "a.safetensors")
    b = st.split([1]).save(tmp_path / "b.safetensors")
    with pytest.raises(ValueError, match="not of the same frames"):
        paired(a, b)
    with pytest.raises(ValueError, match="need image-slot latents and state latents"):
        paired(b, b)
    with pytest.raises(ValueError, match="'effector' last"):
        ReadoutConfig(names=("blue_cube",))
    row = to_state_slots(readout, slots, names_without_effector(readout), 5)
    assert isinstance(row, torch.Tensor) and row.dtype == torch.float32 and row.shape == (5, 9)


def names_without_effector(readout) -> list[str]:
    return list(readout.cfg.names[:-1])


def test_frames_framed_otherwise_than_the_slot_models_are_refused(tmp_path):
    """Encoding a dataset framed otherwise than the slot model's training frames would give
    quietly wrong slots: it stops, naming both framings and the fix."""
    trained = framing(SLOTS)
    other = "squash" if trained == "crop" else "crop"
    root = tmp_path / "other"
    generate(GenerateConfig(task="lt-block4-b2b", out=root, episodes=1, split="test",
                            image_size=(224, 224), framing=other, shard_attempts=2,
                            progress=False))
    with pytest.raises(ValueError, match=f"framed '{other}'.*trained on '{trained}'.*"
                                         f"--framing {trained}"):
        encode_slots(load_model(SLOTS), root, str(SLOTS), progress=False)
