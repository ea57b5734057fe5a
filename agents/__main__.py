"""Training and scoring commands: ``python -m agents {train-slots,eval-slots,encode-latents,
encode-text,train-slotdit,imagine-latents,train-idm,train-readout,eval-plans,ship,
plot-curves,plot-success} ...`` (the commands are in ``agents.cli``).

Training commands set glibc's malloc to keep freed memory (``MALLOC_MMAP_MAX_=0``,
``MALLOC_TRIM_THRESHOLD_``, ``MALLOC_TOP_PAD_``), which more than halves CPU step times of
PyTorch training here; glibc reads them at start-up, so the command re-executes itself once
with them set (``--no-malloc-tuning`` keeps the environment as it is).
"""

from __future__ import annotations

import os
import sys

MALLOC_ENV = {"MALLOC_MMAP_MAX_": "0", "MALLOC_TRIM_THRESHOLD_": "100000000000",
              "MALLOC_TOP_PAD_": "1000000000"}
TRAINING = ("train-slots", "train-slotdit", "encode-latents", "imagine-latents", "train-idm",
            "train-readout")


def _tune_malloc(argv: list[str]) -> None:
    if "--no-malloc-tuning" in argv or all(os.environ.get(k) == v for k, v in MALLOC_ENV.items()):
        return
    env = {**os.environ, **MALLOC_ENV}
    os.execve(sys.executable, [sys.executable, "-m", "agents", *argv], env)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in TRAINING:
        _tune_malloc(argv)
    # imported after the re-exec, so that a training command does not load torch twice
    from agents.cli import main as cli_main

    return cli_main(argv)


if __name__ == "__main__":
    raise SystemExit(main())
