"""``sandbox.output_lock``: one holder at a time, its pid in the message, free again after."""

from __future__ import annotations

import os

import pytest

from sandbox.output_lock import LOCK_NAME, OutputBusyError, output_lock


def test_the_lock_refuses_a_second_holder_and_is_free_after(tmp_path):
    folder = tmp_path / "new" / "out"
    with output_lock(folder) as path:
        assert path == folder / LOCK_NAME and path.read_text() == f"{os.getpid()}\n"
        with pytest.raises(OutputBusyError, match=f"{folder}.*pid {os.getpid()}"):
            with output_lock(folder):
                pass
    with output_lock(folder):                        # released: taken again
        pass
    assert path.read_text() == ""                    # no stale pid left behind
