"""Shared test helpers."""

from __future__ import annotations

import csv
from pathlib import Path


def read_csv(path: Path) -> list[dict[str, str]]:
    """Rows of a CSV file written by the CLIs, as dicts of strings."""
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))
