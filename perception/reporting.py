"""Short markdown reports that set our experiment results beside the thesis's (plain text, no plotting)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from perception.experiments.results import (
    AdaptiveResult,
    ContourFollowingResult,
    ExperimentResult,
    StrategyObjectFields,
    SweepResult,
    ThresholdRecord,
)

TITLES = {
    "passive-discrimination": "Passive discrimination over every class (thesis Fig. 3.12)",
    "active-discrimination": "Passive vs active discrimination (thesis Fig. 3.14, 3.15)",
    "edge-detection": "Edge detection, Algorithm 1 (thesis Fig. 4.2, 4.3)",
    "contour-following": "Contour following, Algorithm 2 (thesis Fig. 4.7-4.9)",
    "smc1": "SMC1, weighted prior, on the circle (thesis Fig. 5.5)",
    "smc2": "SMC2, weighted posterior, on the circle (thesis Fig. 5.6)",
    "adaptive": "Adaptive SMC1 and SMC2: Delta by PIG and DBN, alpha_t learned (thesis Fig. 6.2-6.5)",
    "infogain": "Beyond the thesis: repositioning by expected information gain against the fixation point",
    "fingertips": "Future work: active perception with 1, 2 and 3 fingertips, their likelihoods fused",
}

SHOWN_ALPHAS = (0.0, 0.3, 0.7, 1.0)

SHOWN_THRESHOLDS = (0.0, 0.5, 0.9, 0.99)


def _format(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.3g}" if abs(value) < 100 else f"{value:.0f}"
    if isinstance(value, dict):
        return ", ".join(f"{key} {_format(item)}" for key, item in value.items())
    return str(value)


def _headline_rows(result: ExperimentResult) -> list[tuple[str, str, str]]:
    ours, thesis = result.headline(), result.thesis
    rows = []
    for group in dict.fromkeys([*thesis, *ours]):
        ours_value, thesis_value = ours.get(group, "-"), thesis.get(group, "-")
        if group in ("smc1", "smc2"):  # the adaptive experiment's two strategies: one row per quantity
            for key in dict.fromkeys([*thesis_value, *ours_value]):
                label = f"{group}: {key.replace('_', ' ')}"
                rows.append((label, _format(ours_value.get(key, "-")), _format(thesis_value.get(key, "-"))))
            continue
        rows.append((group.replace("_", " "), _format(ours_value), _format(thesis_value)))
    return rows


def _threshold_table(modes: dict[str, list[ThresholdRecord]], extra: tuple[str, ...] = ()) -> list[str]:
    columns = ("angle_error_deg", "position_error_mm", "reaction_time_taps", "capped_fraction", *extra)
    lines = [
        "| mode | threshold | " + " | ".join(column.replace("_", " ") for column in columns) + " |",
        "| --- | --- |" + " --- |" * len(columns),
    ]
    for mode, records in modes.items():
        for record in records:
            if not _shown(record):
                continue
            cells = " | ".join(_format(record.value(column)) for column in columns)
            lines.append(f"| {mode} | {record.threshold:g} | {cells} |")
    return lines


def _shown(record: ThresholdRecord) -> bool:
    return any(abs(record.threshold - shown) < 1e-9 for shown in SHOWN_THRESHOLDS)


def _strategy_table(records: list[ThresholdRecord], group: str, shown: tuple[Any, ...]) -> list[str]:
    """One row per (``group`` value in ``shown``, shown threshold): the chapter 5-6 experiments."""
    columns = ("angle_error_deg", "position_error_mm", "reaction_time_taps", "on_edge_fraction")
    lines = [
        f"| {group} | threshold | " + " | ".join(column.replace("_", " ") for column in columns) + " |",
        "| --- | --- |" + " --- |" * len(columns),
    ]
    for value in shown:
        for record in records:
            if getattr(record, group) != value or not _shown(record):
                continue
            cells = " | ".join(_format(record.value(column)) for column in columns)
            lines.append(f"| {_format(value)} | {record.threshold:g} | {cells} |")
    return lines


def experiment_report(result: ExperimentResult, figures: list[Path]) -> str:
    """The markdown report of one experiment."""
    config = result.config
    datasets = config.get("datasets", {})
    lines = [
        f"# {TITLES.get(result.experiment, result.experiment)}",
        "",
        f"{config['trials']} trials per threshold, seed {config['seed']}, tap cap {config['max_taps']}, "
        f"fixation target {config['target_position_mm']:g} mm, "
        f"histogram floor {config['histogram_floor']:g}; "
        f"train `{datasets.get('train', '?')}`, test `{datasets.get('test', '?')}`; "
        f"{result.elapsed_s:.1f} s.",
        "",
        "Our figures come from synthetic data (`perception.sensor`), the thesis's from a real iCub "
        "fingertip: compare shapes, not digits.",
        "",
        "| quantity | ours | thesis |",
        "| --- | --- | --- |",
        *(f"| {key} | {ours} | {thesis} |" for key, ours, thesis in _headline_rows(result)),
        "",
    ]
    if isinstance(result, SweepResult):
        lines += _sweep_sections(result)
    elif isinstance(result, AdaptiveResult):
        lines += _adaptive_sections(result)
    elif isinstance(result, ContourFollowingResult):
        for object_name, data in result.objects.items():
            lines += [f"## {object_name} ({data.runs} runs)", ""]
            lines += _threshold_table(data.modes, ("on_edge_fraction", "offset_error_mm"))
            lines.append("")
    else:
        extra = ("edge_reached_fraction",) if result.experiment == "edge-detection" else ()
        lines += ["## Against threshold", "", *_threshold_table(result.modes, extra), ""]
    lines += ["## Figures", "", *(f"![{path.stem}]({path.name})" for path in figures), ""]
    return "\n".join(lines)


def _sweep_sections(result: SweepResult) -> list[str]:
    return [
        f"{_object_description(result)}, {result.runs} runs of "
        f"{result.config['contour_steps']} steps per (alpha, threshold). "
        f"Known forward model: Delta = {result.delta_classes} angle class per step.",
        "",
        "## Against threshold",
        "",
        *_strategy_table(result.modes["active"], "alpha", SHOWN_ALPHAS),
        "",
    ]


def _adaptive_sections(result: AdaptiveResult) -> list[str]:
    lines = [f"{_object_description(result)}.", ""]
    assessment = result.config.get("strategy", {}).get("assessment", "evidence")
    if assessment != "evidence":
        lines += [f"alpha_t judged by the `{assessment}` reading of eqs. 6.11-6.15, not ours.", ""]
    for strategy, records in result.modes.items():
        along = result.along_exploration[strategy]
        correct = along.delta_correct_at_end
        working = along.working_thresholds
        late = result.ours[strategy].delta_correct_late
        lines += [
            f"## {strategy} ({result.runs} runs per threshold)",
            "",
            *_strategy_table(records, "variant", ("non-adaptive", "ideal", "adaptive")),
            "",
            f"Delta right after the last step in {100 * sum(correct) / len(correct):.0f}% "
            "of runs (mean over thresholds); right in "
            f"{100 * late:.0f}% of the last {100 * result.late_fraction:.0f}% of steps at the "
            f"thresholds where chapter 4's perception errs by less than one angle class "
            f"({', '.join(f'{t:g}' for t in working) or 'none'}).",
            "",
        ]
    return lines


def _object_description(result: StrategyObjectFields) -> str:
    """The chapter 5-6 object in words."""
    if result.object == "class-circle":
        landing = {
            "random": "each step lands at a random offset",
            "carried": "each step carries its offset over",
        }[result.landing or "random"]
        return f"Class-built circle (the dataset's angle classes in turn, one class per step; {landing})"
    return (
        f"Geometric circle of {result.circle_radius_mm:g} mm (contour-following's circle runs, so alpha 0 "
        "is its active curve)"
    )


def summary_report(results: list[ExperimentResult]) -> str:
    """One page with every experiment's headline table (for ``tmw experiment all``)."""
    lines = ["# Experiments: ours beside the thesis", ""]
    for result in results:
        lines += [
            f"## {TITLES.get(result.experiment, result.experiment)}",
            "",
            "| quantity | ours | thesis |",
            "| --- | --- | --- |",
            *(f"| {key} | {ours} | {thesis} |" for key, ours, thesis in _headline_rows(result)),
            "",
            f"Details: [{result.experiment}.md]({result.experiment}.md)",
            "",
        ]
    total = sum(result.elapsed_s for result in results)
    lines.append(f"Total experiment time {total:.1f} s.")
    return "\n".join(lines) + "\n"
