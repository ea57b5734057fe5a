"""Observations -> one frame of slots (S, D), keeping whatever state the encoder needs.

``ImageObserver`` runs the frozen stage-1 slot model on the camera frame, frame by frame with
its transition (the previous slots are the state), exactly as ``encode-latents`` did on the
training videos. ``StateObserver`` arranges the privileged object states as the state-slot
representation of ``agents.latents`` (one slot per object on the table, then the
effector), in the order the dataset recorded them; ``CLIPortStateObserver`` as
``agents.cliport_state``'s (kind and colour, ordered by initial position).
``ReadoutObserver`` gives the same state slots from the camera alone: the slot model's slots,
read out to object states by a ``StateReadout``.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
import torch

from agents import cliport_state
from agents.readout.model import to_state_slots
from agents.compact_map import CompactMap
from agents.slots.encode import ENCODINGS
from agents.state_slots import state_frame_slots


class ObservationError(ValueError):
    """An observation the observer cannot turn into slots (wrong size, missing key)."""


class Observer(Protocol):
    """Turns observations into the slots (S, D) the agent plans in; ``image_size``: the camera
    frame size it reads (None: it reads no image)."""

    image_size: tuple[int, int] | None
    encoding: str | None          # how image slots are encoded (ENCODINGS); None: state slots

    def reset(self, obs: dict[str, Any], info: dict[str, Any]) -> torch.Tensor: ...

    def observe(self, obs: dict[str, Any]) -> torch.Tensor: ...


def objects_on_table(info: dict[str, Any], names: list[str], num_slots: int) -> list[str]:
    """The episode's objects (``info['blocks_on_table']``), checked against the state-slot names
    and slot count a checkpoint was trained on."""
    objects = list(info.get("blocks_on_table", []))
    unknown = sorted(set(objects) - set(names))
    if unknown:
        raise ObservationError(f"objects {unknown} are not among the state-slot names the "
                               f"checkpoint was trained on: {names}")
    if len(objects) + 1 > num_slots:
        raise ObservationError(f"{len(objects)} objects and the effector need "
                               f"{len(objects) + 1} slots; the checkpoint has {num_slots}")
    return objects


class StateObserver:
    """Privileged state -> state slots ``[x, y, cos yaw, sin yaw, one-hot name]``."""

    needs_image = False
    image_size = None
    encoding = None

    def __init__(self, names: list[str], num_slots: int) -> None:
        self.names, self.num_slots = list(names), int(num_slots)
        self.objects: list[str] = []

    def reset(self, obs: dict[str, Any], info: dict[str, Any]) -> torch.Tensor:
        self.objects = objects_on_table(info, self.names, self.num_slots)
        return self.observe(obs)

    def observe(self, obs: dict[str, Any]) -> torch.Tensor:
        try:
            state, effector = obs["state"], obs["effector_translation"]
        except KeyError as exc:
            raise ObservationError(f"state slots need obs[{exc.args[0]!r}]") from exc
        pos = np.array([np.asarray(state[o]["position"], float)[:2] for o in self.objects])
        yaw = np.array([float(state[o]["yaw"]) for o in self.objects])
        slots = state_frame_slots(pos.reshape(-1, 2), yaw, self.objects,
                                  np.asarray(effector, float), self.names, self.num_slots)
        return torch.from_numpy(slots)


class CLIPortStateObserver:
    """CLIPort's privileged observation -> ``cliport_state`` slots, in the order fixed at
    reset (the objects' initial position), as the dataset's latents have them."""

    needs_image = False
    image_size = None
    encoding = None

    def __init__(self, num_slots: int) -> None:
        self.num_slots = int(num_slots)
        self.names: list[str] = []
        self.kinds: list[str] = []
        self.colours: list[str] = []

    def reset(self, obs: dict[str, Any], info: dict[str, Any]) -> torch.Tensor:
        state = self._state(obs)
        on_table = [n for n, s in state.items() if int(s["on_table"])]
        if len(on_table) + 1 > self.num_slots:
            raise ObservationError(f"{len(on_table)} objects and the tip need "
                                   f"{len(on_table) + 1} slots; the checkpoint has "
                                   f"{self.num_slots}")
        xy = np.array([np.asarray(state[n]["position"], float)[:2] for n in on_table])
        self.names = [on_table[i] for i in cliport_state.slot_order(xy.reshape(-1, 2))]
        self.kinds = [state[n]["kind"] for n in self.names]
        self.colours = [state[n]["color"] for n in self.names]
        return self.observe(obs)

    def observe(self, obs: dict[str, Any]) -> torch.Tensor:
        state = self._state(obs)
        pos = np.array([np.asarray(state[n]["position"], float)[:3] for n in self.names])
        return torch.from_numpy(cliport_state.frame_slots(
            pos.reshape(-1, 3), self.kinds, self.colours,
            np.asarray(obs["effector_translation"], float), self.num_slots))

    @staticmethod
    def _state(obs: dict[str, Any]) -> dict[str, Any]:
        for key in ("state", "effector_translation"):
            if key not in obs:
                raise ObservationError(f"CLIPort state slots need obs[{key!r}]")
        return obs["state"]


# How the agent's observer finds a frame's slots: ``agents.latents.ENCODINGS``
# (through the transition from the previous frame's, or afresh), or ``window``: afresh at the
# frame ``encode_window - 1`` before, then through the transition up to the newest frame.
OBSERVER_ENCODINGS = ENCODINGS + ("window",)


def check_encoding(encode: str) -> None:
    if encode not in OBSERVER_ENCODINGS:
        raise ValueError(f"encode must be one of {', '.join(OBSERVER_ENCODINGS)}, got {encode!r}")


class ImageObserver:
    """Camera frame -> slots of a frozen ``SlotModel``; the previous slots are its state.

    ``encode`` says how (``OBSERVER_ENCODINGS``):

    - ``recurrent``: through the transition from the previous frame's slots, as
      ``encode-latents`` encodes the training videos. The slot model was trained on 3-frame
      clips; over the 200 frames of a failing closed-loop episode its one-iteration update
      loses the objects (measured as ``bench/slot_binding.py`` does; on 8 such episodes an
      object is owned in 41% of frames at steps 50-99 and 34% after, against 81-86% fresh,
      and its owning slot changes about once a step).
    - ``fresh``: every frame from the initial slots with the first frame's iterations. It
      keeps the objects, bound in the same order frame after frame (each slot starts from its
      own learned initial slot), but its slots lie far from the recurrent ones that the DiT
      and the IDM were trained on (on 40 validation episodes: 2.0 of the slots' frame-to-frame
      variance apart).
    - ``window``: the newest ``window`` frames as one clip, afresh at its first and through
      the transition after, as the slot model was trained (window 4: 0.07 of that variance
      from the recurrent slots; the clips' encoder features are computed once a frame).

    With ``compact`` (the ``CompactMap`` of compact latents, ``agents.compact_map``) each frame's
    slots are returned as their values along the map's kept directions, as the DiT and the IDM
    were trained on them; the state carried forward stays the slot model's own slots.
    """

    needs_image = True

    def __init__(self, model, image_size: tuple[int, int] | None, seed: int,
                 encode: str = "recurrent", window: int = 4,
                 compact: CompactMap | None = None) -> None:
        check_encoding(encode)
        if window < 1:
            raise ValueError(f"the encoding window must be at least 1 frame, got {window}")
        self.model = model.eval()
        self.encode = encode
        self.window = int(window) if encode == "window" else 1
        self.image_size = None if image_size is None else tuple(int(s) for s in image_size)
        self.seed = int(seed)
        self.prev: torch.Tensor | None = None
        self.features: list[torch.Tensor] = []      # the window's frames' encoder features
        self.generator = torch.Generator()
        self.compact = compact

    @property
    def encoding(self) -> str:
        return self.encode

    def reset(self, obs: dict[str, Any], info: dict[str, Any]) -> torch.Tensor:
        self.prev, self.features = None, []
        self.generator.manual_seed(self.seed)
        return self.observe(obs)

    def frame(self, obs: dict[str, Any]) -> torch.Tensor:
        if "rgb" not in obs:
            raise ObservationError("the slot model needs camera frames, but the observation "
                                   "has no 'rgb' (build the env with an image size)")
        rgb = np.asarray(obs["rgb"])
        if self.image_size is not None and tuple(rgb.shape[:2]) != self.image_size:
            h, w = self.image_size
            raise ObservationError(
                f"the slot model was trained on {h}x{w} frames, got {rgb.shape[0]}x"
                f"{rgb.shape[1]}; evaluate with --image-size {h}x{w}")
        return torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1)[None]

    @torch.no_grad()
    def observe(self, obs: dict[str, Any]) -> torch.Tensor:
        if self.encode != "window":
            prev = None if self.encode == "fresh" else self.prev
            slots, _ = self.model.encode_step(self.frame(obs), prev, generator=self.generator)
        else:
            self.features = [*self.features,
                             self.model.features(self.frame(obs))][-self.window:]
            slots = None
            for feats in self.features:
                slots, _ = self.model.encode_step(None, slots, generator=self.generator,
                                                  features=feats)
        self.prev = slots
        return slots[0] if self.compact is None else self.compact.encode(slots[0])

    def snapshot(self) -> tuple[torch.Tensor | None, list[torch.Tensor]]:
        """The state ``observe`` carries forward (the previous slots, the window's features),
        for ``restore``."""
        return self.prev, list(self.features)

    def restore(self, state: tuple[torch.Tensor | None, list[torch.Tensor]]) -> None:
        self.prev, self.features = state[0], list(state[1])


class ReadoutObserver:
    """Camera frame -> image slots (an ``ImageObserver``) -> state slots through a
    ``StateReadout``; which objects are on the table comes from ``info`` at reset (as for
    ``StateObserver``), where each one is comes from the image."""

    needs_image = True

    def __init__(self, image: ImageObserver, readout, num_slots: int) -> None:
        self.image, self.readout, self.num_slots = image, readout.eval(), int(num_slots)
        self.names = list(readout.cfg.names)
        self.objects: list[str] = []
        self.image_history: list[torch.Tensor] = []   # the image slots behind each observation

    @property
    def image_size(self) -> tuple[int, int] | None:
        return self.image.image_size

    @property
    def encoding(self) -> str:
        return self.image.encode

    def reset(self, obs: dict[str, Any], info: dict[str, Any]) -> torch.Tensor:
        self.objects = objects_on_table(info, self.names, self.num_slots)
        self.image_history = []
        return self._read(self.image.reset(obs, info))

    def observe(self, obs: dict[str, Any]) -> torch.Tensor:
        return self._read(self.image.observe(obs))

    def snapshot(self) -> tuple[torch.Tensor | None, int]:
        return self.image.snapshot(), len(self.image_history)

    def restore(self, state: tuple[torch.Tensor | None, int]) -> None:
        self.image.restore(state[0])
        del self.image_history[state[1]:]

    def _read(self, slots: torch.Tensor) -> torch.Tensor:
        self.image_history.append(slots)
        return to_state_slots(self.readout, slots, self.objects, self.num_slots)


def peek(observer, observations: list[dict[str, Any]]) -> torch.Tensor:
    """Slots (N, S, D) of ``observations`` that continue from the observer's present state,
    leaving that state as it was (for looking ahead in a shadow env). Observers that carry state
    between observations have ``snapshot``/``restore``; the state observers carry none."""
    stateful = hasattr(observer, "snapshot")
    saved = observer.snapshot() if stateful else None
    try:
        return torch.stack([observer.observe(obs) for obs in observations])
    finally:
        if stateful:
            observer.restore(saved)
