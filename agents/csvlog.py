"""Append-only CSV logs for training runs: a header when the file is new, a flush per row, so
a resumed run continues the same file and a killed one loses nothing written."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any


class CsvLog:
    def __init__(self, path: Path, fields: list[str]) -> None:
        self.path, self.fields = path, fields
        new = not path.exists()
        self.file = path.open("a", newline="")
        self.writer = csv.DictWriter(self.file, fieldnames=fields, extrasaction="ignore")
        if new:
            self.writer.writeheader()

    def write(self, row: dict[str, Any]) -> None:
        self.writer.writerow(row)
        self.file.flush()

    def close(self) -> None:
        self.file.close()
