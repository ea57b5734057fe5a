"""The checkout that the device tool would send to a GPU machine for the burst
(``bench/gpu_burst.sh``: tracked files and untracked files git does not ignore) stays within
the 64 MiB it carries; the test names the largest files when it does not."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LIMIT = 64 * 2**20


def _listed(*args: str) -> list[str]:
    run = subprocess.run(["git", "ls-files", "-z", *args], cwd=ROOT, capture_output=True,
                         check=False)
    if run.returncode != 0:
        pytest.skip(f"not a git checkout ({run.stderr.decode()[:200]})")
    return [p for p in run.stdout.decode().split("\0") if p]


def test_the_checkout_sent_to_a_gpu_machine_is_at_most_64_mib():
    files = set(_listed()) | set(_listed("--others", "--exclude-standard"))
    sizes = {f: (ROOT / f).stat().st_size for f in files if (ROOT / f).is_file()}
    total = sum(sizes.values())
    largest = sorted(sizes, key=sizes.get, reverse=True)[:8]
    assert total <= LIMIT, (f"the checkout is {total / 2**20:.1f} MiB, over the 64 MiB a GPU "
                            f"burst sends; the largest files: "
                            + ", ".join(f"{f} {sizes[f] / 2**20:.1f} MiB" for f in largest))
