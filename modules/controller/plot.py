"""The traced contour over the object, like the thesis's Fig. 4.8 and 4.11 (matplotlib, at the edge)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from tactile_mw.files import atomic_file


def plot_contour(
    path: Path,
    outline: list[list[float]],
    taps: list[tuple[float, float]],
    steps: list[Any],
    title: str = "",
) -> Path:
    """Object outline (dotted), every tap (small circles), each decision (crosses joined by the trace)."""
    figure, ax = plt.subplots(figsize=(6, 6))
    if outline:
        xs, ys = zip(*outline, strict=False)
        ax.plot(xs, ys, ":", color="black", label="object edge")
    if taps:
        tx, ty = zip(*taps, strict=False)
        ax.plot(tx, ty, "o", ms=3, mfc="none", color="tab:green", alpha=0.6, label="taps")
    if steps:
        sx = [s.x_mm for s in steps]
        sy = [s.y_mm for s in steps]
        ax.plot(sx, sy, "-x", color="tab:red", lw=1, label="decisions")
        ax.plot(sx[:1], sy[:1], "s", color="tab:blue", label="start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(title, fontsize=9)
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    with atomic_file(path, sync=False) as stream:
        figure.savefig(stream, format="png", dpi=110, bbox_inches="tight")
    plt.close(figure)
    return path
