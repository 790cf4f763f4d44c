"""Figures in the thesis's style (matplotlib, Agg backend). The library core never imports this module."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from perception.dataset import TactileDataset
from perception.sensor import ICUB_TAXEL_XZ_MM

PASSIVE_COLOUR = "#d62728"  # the thesis draws passive perception in red, dashed
ACTIVE_COLOUR = "#2ca02c"  # and active perception in green, solid


def taxel_colours(n_taxels: int) -> list[tuple[float, float, float, float]]:
    cmap = plt.get_cmap("tab20" if n_taxels > 10 else "tab10")
    return [cmap(i % cmap.N) for i in range(n_taxels)]


def save(figure: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(figure)
    return path


# --- datasets (Fig. 3.8, Appendix A) -----------------------------------------------------------------------
def _draw_taxel_layout(ax: Axes, n_taxels: int) -> None:
    colours = taxel_colours(n_taxels)
    if n_taxels == len(ICUB_TAXEL_XZ_MM):
        xz = np.asarray(ICUB_TAXEL_XZ_MM)
    else:
        xz = np.stack([np.arange(n_taxels, dtype=float), np.zeros(n_taxels)], axis=1)
    ax.scatter(xz[:, 1], xz[:, 0], s=110, c=colours, edgecolors="k")
    for k, (x, z) in enumerate(xz):
        ax.annotate(str(k), (z, x), ha="center", va="center", fontsize=6)
    ax.set_title("taxels (tip down)", fontsize=8)
    ax.set_aspect("equal")
    ax.margins(0.25)
    ax.set_xticks([])
    ax.set_yticks([])


def plot_taps(dataset: TactileDataset, angle_indices: Sequence[int], path: Path, title: str) -> Path:
    """Every tap of the chosen angle rows, concatenated along the offset axis, one colour per taxel."""
    n_panels = len(angle_indices) + 1
    columns = min(6, n_panels)
    rows = int(np.ceil(n_panels / columns))
    figure, axes = plt.subplots(rows, columns, figsize=(2.6 * columns, 1.9 * rows), squeeze=False)
    colours = taxel_colours(dataset.n_taxels)
    # Each tap's samples are spread evenly over the offset interval up to the next tap.
    spacing = float(np.median(np.diff(dataset.offsets_mm))) if dataset.n_taps > 1 else 1.0
    within = np.arange(dataset.n_samples) / dataset.n_samples * spacing
    x = (dataset.offsets_mm[:, None] + within[None, :]).ravel()
    flat_axes = axes.ravel()
    for ax, angle in zip(flat_axes, angle_indices, strict=False):
        taps = dataset.taps[angle].astype(np.float64)  # (n_taps, n_taxels, n_samples)
        for k in range(dataset.n_taxels):
            ax.plot(x, taps[:, k, :].ravel(), color=colours[k], linewidth=0.4)
        ax.set_title(f"{dataset.angles_deg[angle]:g} deg", fontsize=8)
        ax.set_ylim(0, 255)
        ax.tick_params(labelsize=6)
    for ax in flat_axes[len(angle_indices) : -1]:
        ax.axis("off")
    _draw_taxel_layout(flat_axes[-1], dataset.n_taxels)
    for ax in axes[-1]:
        ax.set_xlabel("offset (mm)", fontsize=7)
    for ax in axes[:, 0]:
        ax.set_ylabel("pressure", fontsize=7)
    figure.suptitle(title, fontsize=10)
    figure.tight_layout()
    return save(figure, path)


def plot_dataset(
    dataset: TactileDataset, out: Path, *, all_angles: bool = False, stem: str = "taps"
) -> list[Path]:
    """Fig. 3.8 (every 20 degrees, or 18 evenly spread rows) or, with ``all_angles``, Appendix A (every row,
    24 to a page)."""
    label = dataset.meta.get("session", "dataset")
    if not all_angles:
        count = min(18, dataset.n_angles)
        chosen = sorted({round(float(i)) for i in np.linspace(0, dataset.n_angles, count, endpoint=False)})
        return [
            plot_taps(dataset, chosen, out / f"{stem}.png", f"{label}: taps at {len(chosen)} edge angles")
        ]
    pages = []
    per_page = 24
    for page, start in enumerate(range(0, dataset.n_angles, per_page)):
        chosen = list(range(start, min(start + per_page, dataset.n_angles)))
        first, last = dataset.angles_deg[chosen[0]], dataset.angles_deg[chosen[-1]]
        title = f"{label}: angle classes {first:g} to {last:g} deg"
        pages.append(plot_taps(dataset, chosen, out / f"{stem}-{page + 1}.png", title))
    return pages
