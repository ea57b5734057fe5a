"""Where the compute commands run (``--device``): ``auto`` (the first CUDA GPU where torch
sees one, else the CPU), ``cpu``, ``cuda`` or ``cuda:N``.

Randomness stays on the CPU: batches, noise levels and noise are drawn from seeded CPU
generators and then moved, so a run draws the same numbers on any device (its results still
differ in the last bits, as the device's arithmetic does). On a CUDA device float32 matrix
products may use TensorFloat-32 (``torch.set_float32_matmul_precision("high")``), the usual
choice for training; a run records where it ran (``describe``).
"""

from __future__ import annotations

import re
from typing import Any

import torch

CHOICES = "auto, cpu, cuda, cuda:N"
_NAME = re.compile(r"^(auto|cpu|cuda(:\d+)?)$")


def resolve(name: str | torch.device = "auto", what: str = "--device") -> torch.device:
    """The device ``name`` stands for on this machine; a clear error (naming the option as
    ``what``) for a name that is not one of ``CHOICES`` or a GPU this torch does not see."""
    if isinstance(name, torch.device):
        name = str(name)
    if not _NAME.match(str(name)):
        raise ValueError(f"{what} must be one of {CHOICES}, got {name!r}")
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    device = torch.device(name)
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"{what} {name}: this torch ({torch.__version__}) sees no CUDA "
                             f"GPU; valid here: cpu, auto")
        count = torch.cuda.device_count()
        if device.index is not None and device.index >= count:
            raise ValueError(f"{what} {name}: torch sees {count} CUDA GPU(s), "
                             f"cuda:0 to cuda:{count - 1}")
        torch.set_float32_matmul_precision("high")
    return device


def describe(device: torch.device) -> dict[str, Any]:
    """The run's record of where it ran: the device, and a GPU's name and matmul precision."""
    out: dict[str, Any] = {"device": str(device)}
    if device.type == "cuda":
        out["gpu"] = torch.cuda.get_device_name(device)
        out["float32_matmul_precision"] = torch.get_float32_matmul_precision()
    return out
