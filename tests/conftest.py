"""Shared test helpers."""

from __future__ import annotations

import csv
from pathlib import Path


def read_csv(path: Path) -> list[dict[str, str]]:
    """Rows of a CSV file written by the CLIs, as dicts of strings."""
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def assert_png_drawn(path: Path, min_colours: int = 8, min_drawn: float = 0.01, min_coloured: int = 200):
    """``path`` is a PNG with a plot in it, not a blank or empty canvas: at least ``min_colours`` distinct
    colours, at least ``min_drawn`` of its pixels off the background (its most frequent colour) and at
    least ``min_coloured`` pixels of colour (not grey: the data, where axes and text are black)."""
    import matplotlib.image
    import numpy as np

    img = matplotlib.image.imread(path)
    rgb = np.round(np.asarray(img)[..., :3] * 255).astype(np.int16).reshape(-1, 3)
    colours, counts = np.unique(rgb, axis=0, return_counts=True)
    drawn = 1.0 - counts.max() / len(rgb)
    coloured = int((rgb.max(axis=1) - rgb.min(axis=1) > 40).sum())
    assert len(colours) >= min_colours, f"{path}: only {len(colours)} colours"
    assert drawn >= min_drawn, f"{path}: {100 * drawn:.2f} % of the pixels off the background"
    assert coloured >= min_coloured, f"{path}: {coloured} coloured pixels"
