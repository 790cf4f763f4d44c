"""Figures in the thesis's style (matplotlib, Agg backend). The library core never imports this module."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from perception.dataset import TactileDataset
from perception.experiments.results import (
    ActiveDiscriminationResult,
    AdaptiveResult,
    ContourFollowingResult,
    Curves,
    EdgeDetectionResult,
    ExperimentResult,
    InfogainResult,
    PassiveDiscriminationResult,
    StrategyObjectFields,
    SweepResult,
    ThresholdLabel,
    ThresholdRecord,
    Variant,
)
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


# --- experiment figures -------------------------------------------------------------------------------------
def _mode_style(mode: str) -> dict[str, Any]:
    if mode == "passive":
        return {
            "color": PASSIVE_COLOUR,
            "linestyle": "--",
            "marker": "o",
            "markersize": 3,
            "label": "passive",
        }
    return {"color": ACTIVE_COLOUR, "linestyle": "-", "marker": "o", "markersize": 3, "label": "active"}


def _series(records: Sequence[ThresholdRecord], key: str) -> np.ndarray:
    return np.asarray([record.value(key) for record in records])


def plot_passive_discrimination(result: PassiveDiscriminationResult, out: Path) -> list[Path]:
    """Fig. 3.12: angle error of every class (top) and by position class (bottom)."""
    positions = np.asarray(result.position_centres_mm)
    angles = np.asarray(result.angles_deg)
    class_map = result.class_map["passive"]
    by_position = result.by_position["passive"]
    thresholds = result.config["thresholds"]
    figure, (top, bottom) = plt.subplots(2, 1, figsize=(7.5, 8), gridspec_kw={"height_ratios": [3, 2]})
    image = top.imshow(
        np.asarray(class_map.angle_error_deg),
        aspect="auto",
        origin="lower",
        cmap="Reds",
        extent=(positions[0] - 0.5, positions[-1] + 0.5, angles[0], angles[-1] + (angles[1] - angles[0])),
        vmin=0,
    )
    figure.colorbar(image, ax=top, label="angle error (deg)")
    top.set_ylabel("angle class (deg)")
    top.set_xlabel("position class (mm)")
    top.set_title(f"passive perception, threshold {class_map.threshold:g}: angle error per class")
    cmap = plt.get_cmap("Greys")
    for index, errors in enumerate(by_position.angle_error_deg):
        shade = cmap(0.25 + 0.6 * index / max(len(thresholds) - 1, 1))
        bottom.plot(positions, errors, color=shade, linewidth=0.8)
    bottom.plot(positions, by_position.best_angle_error_deg, color=PASSIVE_COLOUR, linewidth=2, label="best")
    best = by_position.best_position_mm
    bottom.axvline(best, color="k", linestyle=":", linewidth=1)
    bottom.annotate(
        f"best: {by_position.best_position_error_deg:.1f} deg at {best:g} mm",
        (best, by_position.best_position_error_deg),
        textcoords="offset points",
        xytext=(8, 30),
        fontsize=8,
    )
    bottom.set_xlabel("position class (mm)")
    bottom.set_ylabel("mean angle error (deg)")
    bottom.set_title("angle error by position (grey: each threshold, light to dark)", fontsize=9)
    bottom.legend(fontsize=8)
    figure.tight_layout()
    return [save(figure, out / "fig-3.12-passive-by-position.png")]


def _against_threshold(axes: Sequence[Axes], modes: Curves, keys: Sequence[tuple[str, str]]) -> None:
    for ax, (key, label) in zip(axes, keys, strict=True):
        for mode, records in modes.items():
            ax.plot(_series(records, "threshold"), _series(records, key), **_mode_style(mode))
        ax.set_xlabel("belief threshold")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)


def _against_reaction_time(axes: Sequence[Axes], modes: Curves, keys: Sequence[tuple[str, str]]) -> None:
    for ax, (key, label) in zip(axes, keys, strict=True):
        for mode, records in modes.items():
            ax.plot(_series(records, "reaction_time_taps"), _series(records, key), **_mode_style(mode))
        ax.set_xlabel("reaction time (taps)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)


ERRORS = (("angle_error_deg", "angle error (deg)"), ("position_error_mm", "position error (mm)"))


def _error_grid(
    axes: Any,
    records: Sequence[ThresholdRecord],
    style: dict[str, Any],
    top: Sequence[tuple[str, str]] = ERRORS,
) -> None:
    """One curve on a grid of panels: each figure of ``top`` against the belief threshold (first row),
    each error against the reaction time (second row)."""
    for column, (key, label) in enumerate(top):
        axes[0, column].plot(_series(records, "threshold"), _series(records, key), **style)
        axes[0, column].set_xlabel("belief threshold")
        axes[0, column].set_ylabel(label)
    for column, (key, label) in enumerate(ERRORS):
        axes[1, column].plot(_series(records, "reaction_time_taps"), _series(records, key), **style)
        axes[1, column].set_xlabel("reaction time (taps)")
        axes[1, column].set_ylabel(label)


def plot_active_discrimination(result: ActiveDiscriminationResult, out: Path) -> list[Path]:
    """Fig. 3.14 (errors and reaction time against threshold) and Fig. 3.15 (errors against reaction time)."""
    modes = result.modes
    figure, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    _against_threshold(axes, modes, (*ERRORS, ("reaction_time_taps", "reaction time (taps)")))
    figure.suptitle("passive vs active perception against belief threshold (thesis Fig. 3.14)", fontsize=10)
    figure.tight_layout()
    first = save(figure, out / "fig-3.14-against-threshold.png")
    figure, axes = plt.subplots(1, 2, figsize=(8.5, 3.6))
    _against_reaction_time(axes, modes, ERRORS)
    figure.suptitle("passive vs active perception against reaction time (thesis Fig. 3.15)", fontsize=10)
    figure.tight_layout()
    return [first, save(figure, out / "fig-3.15-against-reaction-time.png")]


def plot_edge_detection(result: EdgeDetectionResult, out: Path) -> list[Path]:
    """Fig. 4.2 (low threshold) and 4.3 (high threshold): the fingertip's position, tap by tap."""
    paths = []
    edge_low, edge_high = result.edge_region_mm
    positions = np.asarray(result.position_centres_mm)
    span = (positions[0] - 0.5, positions[-1] + 0.5)
    figures: tuple[tuple[ThresholdLabel, str], ...] = (("low", "4.2"), ("high", "4.3"))
    for label, figure_number in figures:
        figure, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
        for ax, mode in zip(axes, ("passive", "active"), strict=True):
            example = result.example(mode, label)
            ax.axhspan(span[0], edge_low - 0.5, color="#8c6d31", alpha=0.12)
            ax.axhspan(edge_low - 0.5, edge_high + 0.5, color="#1f77b4", alpha=0.15)
            ax.axhspan(edge_high + 0.5, span[1], color="#cccccc", alpha=0.25)
            for name, y in (
                ("flat", span[0] + 1),
                ("edge", 0.5 * (edge_low + edge_high)),
                ("air", span[1] - 1),
            ):
                ax.text(
                    0.98, y, name, transform=ax.get_yaxis_transform(), ha="right", va="center", fontsize=8
                )
            style = _mode_style(mode)
            for path in example.paths_mm:
                taps = np.arange(1, len(path) + 1)
                ax.plot(
                    taps, path, color=style["color"], alpha=0.5, linewidth=0.8, marker="o", markersize=2.5
                )
                ax.plot(taps[-1], path[-1], color="k", marker="x", markersize=4)
            ax.set_title(
                f"{mode}, threshold {example.threshold:g}: edge reached in "
                f"{100 * example.edge_reached_fraction:.0f}%, {example.reaction_time_taps:.1f} taps",
                fontsize=9,
            )
            ax.set_xlabel("tap")
            ax.set_ylim(*span)
            longest = max((len(path) for path in example.paths_mm), default=1)
            ax.set_xlim(0.5, max(longest, 3) + 0.5)
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        axes[0].set_ylabel("position (mm)")
        figure.suptitle(
            f"edge detection, {label} threshold (thesis Fig. {figure_number}); x: decision", fontsize=10
        )
        figure.tight_layout()
        paths.append(save(figure, out / f"fig-{figure_number}-edge-detection-{label}.png"))
    figure, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    _against_threshold(
        axes,
        result.modes,
        (
            ("edge_reached_fraction", "edge reached (fraction)"),
            ("position_error_mm", "position error (mm)"),
            ("reaction_time_taps", "reaction time (taps)"),
        ),
    )
    figure.suptitle("edge detection against belief threshold", fontsize=10)
    figure.tight_layout()
    paths.append(save(figure, out / "edge-detection-against-threshold.png"))
    return paths


def _band(outline: np.ndarray, shape: str, distance: float) -> np.ndarray:
    """The outline moved ``distance`` mm along its outward normal (the limits of the offset band)."""
    if shape == "Circle":
        centre = outline.mean(axis=0)
        radial = outline - centre
        radius = np.hypot(radial[:, 0], radial[:, 1])[:, None]
        return centre + radial * (radius + distance) / radius
    tangent = np.gradient(outline, axis=0)
    normal = np.stack([tangent[:, 1], -tangent[:, 0]], axis=1)
    normal /= np.hypot(normal[:, 0], normal[:, 1])[:, None]
    return outline + distance * normal


def plot_contour_following(result: ContourFollowingResult, out: Path) -> list[Path]:
    """Fig. 4.7 (line), 4.8 (circle): traced paths; Fig. 4.9: errors against threshold and reaction time."""
    written = []
    for name, figure_number in (("line", "4.7"), ("circle", "4.8")):
        example = result.paths[name]
        outline = np.asarray(example.outline)
        figure, axes = plt.subplots(2, 2, figsize=(10, 9))
        for row, mode in enumerate(("passive", "active")):
            labels: tuple[ThresholdLabel, ...] = ("low", "high")
            for column, label in enumerate(labels):
                ax = axes[row, column]
                panel = example.panel(mode, label)
                colour = PASSIVE_COLOUR if mode == "passive" else ACTIVE_COLOUR
                ax.plot(outline[:, 0], outline[:, 1], "k:", linewidth=1.2)
                for limit in example.band_mm:
                    band = _band(outline, example.shape, limit)
                    ax.plot(band[:, 0], band[:, 1], "k-", linewidth=0.6, alpha=0.6)
                taps = np.asarray([pose for step in panel.taps for pose in step])
                decisions = np.asarray(panel.decisions)
                ax.plot(decisions[:, 0], decisions[:, 1], color=colour, linewidth=0.8, alpha=0.7)
                ax.scatter(taps[:, 0], taps[:, 1], s=14, facecolors="none", edgecolors=colour, linewidths=0.6)
                ax.scatter(decisions[:1, 0], decisions[:1, 1], s=40, color="k", marker="^", zorder=3)
                ax.set_title(
                    f"{mode}, threshold {panel.threshold:g}: {panel.angle_error_deg:.1f} deg, "
                    f"{panel.reaction_time_taps:.1f} taps/step",
                    fontsize=9,
                )
                ax.set_aspect("equal")
                if name == "line":
                    pad = 8.0
                    ax.set_xlim(taps[:, 0].min() - pad, taps[:, 0].max() + pad)
                    ax.set_ylim(taps[:, 1].min() - pad, taps[:, 1].max() + pad)
                ax.set_xlabel("x (mm)")
                ax.set_ylabel("y (mm)")
        title = "line" if name == "line" else f"circle of {result.circle_radius_mm:g} mm radius"
        if name == "line" and example.line_angle_deg is not None:
            title += f" (edge angle {example.line_angle_deg:g} deg)"
        figure.suptitle(
            f"contour following of a {title} (thesis Fig. {figure_number}); triangle: start", fontsize=10
        )
        figure.tight_layout()
        written.append(save(figure, out / f"fig-{figure_number}-contour-{name}.png"))
    figure, axes = plt.subplots(2, 2, figsize=(10, 7.5))
    for name, marker in (("circle", "o"), ("line", "s")):
        modes = result.objects[name].modes
        for mode, records in modes.items():
            _error_grid(axes, records, {**_mode_style(mode), "marker": marker, "label": f"{mode}, {name}"})
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    figure.suptitle(
        "contour following: accuracy against threshold and reaction time (thesis Fig. 4.9)", fontsize=10
    )
    figure.tight_layout()
    written.append(save(figure, out / "fig-4.9-contour-errors.png"))
    return written


# --- chapters 5 and 6 -------------------------------------------------------------------------------------
STRATEGY_FIGURES = {"smc1": ("5.5", "weighted prior (SMC1)"), "smc2": ("5.6", "weighted posterior (SMC2)")}
ADAPTIVE_FIGURES = {"smc1": ("6.2", "6.3"), "smc2": ("6.4", "6.5")}
# The thesis's colours for chapter 6: chapter 4 blue, the ideal known forward model purple, adaptive green.
VARIANT_STYLES: dict[Variant, dict[str, str]] = {
    "non-adaptive": {"color": "#1f77b4", "label": "non-adaptive (alpha 0: chapter 4)"},
    "ideal": {"color": "#7b3294", "label": "ideal (known Delta, best alpha)"},
    "adaptive": {"color": ACTIVE_COLOUR, "label": "adaptive (PIG + DBN, alpha_t)"},
}
REACTION = ("reaction_time_taps", "reaction time (taps)")


def _alpha_colour(alpha: float) -> Any:
    """Light (alpha 0) to dark (alpha 1), as the thesis's coloured scale curves."""
    return plt.get_cmap("Greens")(0.25 + 0.75 * alpha)


def _object_name(result: StrategyObjectFields) -> str:
    """The chapter 5-6 object of ``result``, for titles."""
    if result.object == "class-circle":
        return f"class-built circle ({result.landing} landing)"
    return "geometric circle"


def plot_strategy_sweep(result: SweepResult, out: Path) -> list[Path]:
    """Fig. 5.5 / 5.6: errors and reaction time against threshold, errors against reaction time, one curve
    per alpha; and the best angle error each alpha reaches."""
    number, title = STRATEGY_FIGURES[result.strategy]
    figure, axes = plt.subplots(2, 3, figsize=(13, 7.5))
    for alpha in result.alphas:
        curve = result.curve(alpha)
        style = {"color": _alpha_colour(alpha), "marker": "o", "markersize": 2.5, "linewidth": 1.1}
        _error_grid(axes, curve, {**style, "label": f"alpha {alpha:g}"}, (*ERRORS, REACTION))
    best = [min(r.angle_error_deg for r in result.curve(alpha)) for alpha in result.alphas]
    colours = [_alpha_colour(alpha) for alpha in result.alphas]
    axes[1, 2].bar([f"{alpha:g}" for alpha in result.alphas], best, color=colours, edgecolor="k")
    axes[1, 2].set_xlabel("confidence factor alpha")
    axes[1, 2].set_ylabel("best angle error over thresholds (deg)")
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
    axes[0, 0].set_yscale("log")
    axes[1, 0].set_yscale("log")
    axes[0, 0].legend(fontsize=6, ncol=2)
    figure.suptitle(
        f"contour following of the {_object_name(result)} with the {title} strategy, known forward model "
        f"(thesis Fig. {number}); light to dark: alpha 0 to 1",
        fontsize=10,
    )
    figure.tight_layout()
    return [save(figure, out / f"fig-{number}-{result.strategy}.png")]


def plot_adaptive(result: AdaptiveResult, out: Path) -> list[Path]:
    """Fig. 6.2 / 6.4 (adaptive against non-adaptive and ideal) and 6.3 / 6.5 (the forward model's error
    and alpha_t along the exploration, one curve per threshold)."""
    written = []
    for strategy, (comparison, along_number) in ADAPTIVE_FIGURES.items():
        figure, axes = plt.subplots(2, 2, figsize=(10, 7.5))
        for variant, style in VARIANT_STYLES.items():
            curve = result.curve(strategy, variant)
            label = style["label"]
            if variant == "ideal":
                label += f" = {curve[0].alpha:g}"
            _error_grid(
                axes, curve, {"color": style["color"], "marker": "o", "markersize": 2.5, "label": label}
            )
        for ax in axes.ravel():
            ax.grid(alpha=0.3)
            ax.set_yscale("log")
        axes[0, 0].legend(fontsize=7)
        figure.suptitle(
            f"adaptive {strategy.upper()} on the {_object_name(result)} (thesis Fig. {comparison})",
            fontsize=10,
        )
        figure.tight_layout()
        written.append(save(figure, out / f"fig-{comparison}-adaptive-{strategy}.png"))

        along = result.along_exploration[strategy]
        thresholds = along.thresholds
        figure, axes = plt.subplots(1, 2, figsize=(11, 4))
        cmap = plt.get_cmap("viridis")
        for index, threshold in enumerate(thresholds):
            colour = cmap(index / max(len(thresholds) - 1, 1))
            steps = np.arange(1, len(along.alpha[index]) + 1)
            axes[0].plot(steps, along.forward_model_error_deg[index], color=colour, linewidth=1)
            axes[1].plot(steps, along.alpha[index], color=colour, linewidth=1, label=f"{threshold:g}")
        axes[0].set_ylabel("forward model error |Delta - true| (deg)")
        axes[1].set_ylabel("confidence factor alpha_t")
        axes[1].set_ylim(0, 1)
        for ax in axes:
            ax.set_xlabel("exploration step")
            ax.grid(alpha=0.3)
        colourbar = figure.colorbar(
            plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(thresholds[0], thresholds[-1])), ax=axes
        )
        colourbar.set_label("belief threshold")
        figure.suptitle(
            f"adaptive {strategy.upper()}: the learnt forward model and alpha_t along the exploration, mean "
            f"over {result.runs} runs (thesis Fig. {along_number})",
            fontsize=10,
        )
        written.append(save(figure, out / f"fig-{along_number}-adaptive-{strategy}-along.png"))
    return written


def plot_infogain(result: InfogainResult, out: Path) -> list[Path]:
    """Fixation (eq. 3.12) against information-gain repositioning: errors and reaction time against
    threshold, errors against reaction time (the layout of Fig. 3.14-3.15)."""
    styles = {
        "active": {
            "color": ACTIVE_COLOUR,
            "marker": "o",
            "markersize": 3,
            "label": "fixation point (eq. 3.12)",
        },
        "infogain": {"color": "#ff7f0e", "marker": "s", "markersize": 3, "label": "information gain"},
    }
    figure, axes = plt.subplots(2, 3, figsize=(13, 7))
    for mode, records in result.modes.items():
        _error_grid(axes, records, styles[mode], (*ERRORS, REACTION))
    positions = result.tap_positions
    names = list(positions)
    axes[1, 2].bar(
        [styles[name]["label"] for name in names],
        [positions[name].mean_tap_position_mm for name in names],
        yerr=[positions[name].tap_position_sd_mm for name in names],
        color=[styles[name]["color"] for name in names],
        capsize=4,
    )
    axes[1, 2].axhline(result.fixation_mm, color="k", linestyle=":", linewidth=1)
    axes[1, 2].set_ylabel("position of the taps after a move (mm, mean and sd)")
    axes[1, 2].tick_params(axis="x", labelsize=7)
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
    axes[0, 0].set_yscale("log")
    axes[1, 0].set_yscale("log")
    axes[0, 0].legend(fontsize=8)
    figure.suptitle(
        "active discrimination: fixation point against information-gain repositioning", fontsize=10
    )
    figure.tight_layout()
    return [save(figure, out / "infogain-against-fixation.png")]


def plot_fingertips(experiment: ExperimentResult, out: Path) -> list[Path]:
    """Reaction time and angle error against threshold, and angle error against reaction time."""
    result = experiment.to_json()
    figure, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    for mode, records in result["modes"].items():
        thresholds = [record["threshold"] for record in records]
        taps = [record["reaction_time_taps"] for record in records]
        errors = [record["angle_error_deg"] for record in records]
        axes[0].plot(thresholds, taps, marker="o", markersize=3, label=mode)
        axes[1].plot(thresholds, errors, marker="o", markersize=3, label=mode)
        axes[2].plot(taps, errors, marker="o", markersize=3, label=mode)
    for ax, (x, y) in zip(
        axes,
        (
            ("belief threshold", "reaction time (taps)"),
            ("belief threshold", "angle error (deg)"),
            ("reaction time (taps)", "angle error (deg)"),
        ),
        strict=True,
    ):
        ax.set_xlabel(x)
        ax.set_ylabel(y)
        ax.grid(alpha=0.3)
    axes[1].set_yscale("log")
    axes[2].set_yscale("log")
    axes[0].legend(fontsize=8)
    figure.suptitle(
        f"active perception on the {result['circle_radius_mm']:g} mm circle with several fingertips "
        f"({result['spacing_mm']:g} mm apart, {result['direction']} the exploration axis)",
        fontsize=10,
    )
    figure.tight_layout()
    return [save(figure, out / "fingertips-against-threshold.png")]


EXPERIMENT_PLOTS: dict[str, Callable[[Any, Path], list[Path]]] = {
    "passive-discrimination": plot_passive_discrimination,
    "active-discrimination": plot_active_discrimination,
    "edge-detection": plot_edge_detection,
    "contour-following": plot_contour_following,
    "smc1": plot_strategy_sweep,
    "smc2": plot_strategy_sweep,
    "adaptive": plot_adaptive,
    "infogain": plot_infogain,
    "fingertips": plot_fingertips,
}


def plot_experiment(result: ExperimentResult, out: Path) -> list[Path]:
    """The figures of ``result`` (its model is the one its experiment returns)."""
    return EXPERIMENT_PLOTS[result.experiment](result, out)
