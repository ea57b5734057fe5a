"""How a frame whose aspect differs from the camera's own is framed (e.g. 224x224 from
LanguageTable's 320x180 camera): ``crop`` renders at the requested aspect with the camera's
vertical FOV, which keeps the centre and cuts the sides; ``squash`` renders the camera's full view
at its own aspect and resizes it to the requested size, as datasets resize the original's
frames. Names only (no renderer), so dataset readers and checkpoints can use them without
loading MuJoCo.
"""

from __future__ import annotations

FRAMINGS = ("squash", "crop")
DEFAULT_FRAMING = "squash"
# Datasets and checkpoints from before framing was recorded were rendered with ``crop``.
LEGACY_FRAMING = "crop"


def check_framing_name(framing: str) -> str:
    """``framing`` if it is one of ``FRAMINGS``; else a ValueError naming the valid ones."""
    if framing not in FRAMINGS:
        raise ValueError(f"unknown framing {framing!r}; valid: {', '.join(FRAMINGS)}")
    return framing


def source_size(size: tuple[int, int], native: tuple[int, int] | None,
                framing: str) -> tuple[int, int] | None:
    """The size to render at for a ``size`` frame of a camera whose own frame is ``native``
    (None: it has none, so the requested aspect is used): None to render ``size`` directly."""
    check_framing_name(framing)
    if framing == "crop" or native is None:
        return None
    h, w = size
    aspect = native[1] / native[0]
    if abs(w / h - aspect) < 1e-3:
        return None
    return (h, round(h * aspect)) if w / h < aspect else (round(w / aspect), w)
