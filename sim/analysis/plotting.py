"""Headless matplotlib (Agg) for the analysis figures; nothing is shown on a screen."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (backend must be chosen first)


def new_figure(width_in: float = 6.4, height_in: float = 4.8):
    """A figure and axes of the given size (inches)."""
    return plt.subplots(figsize=(width_in, height_in))


def save_figure(fig, path: str | Path, dpi: int = 120) -> Path:
    """Write ``fig`` as PNG to ``path`` (parent directories created) and close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi, format="png")
    plt.close(fig)
    return path


def write_json(data: Any, path: str | Path) -> Path:
    """Write ``data`` as indented JSON (NaN written as null by the callers' own cleaning)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2, allow_nan=False))
    return path
