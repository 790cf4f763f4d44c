"""The tap segmenter and the skin backend's config, in pure Python (no YARP needed)."""

from __future__ import annotations

import numpy as np
import pytest

from modules.backends import SensorBackendConfig
from modules.tactile_sensor.yarp_skin import TapSegmenter
from tactile_mw.errors import ConfigError


def press_stream(
    press_frames: int, rest_before: int = 10, rest_after: int = 60, n: int = 12
) -> list[np.ndarray]:
    return [np.zeros(n)] * rest_before + [np.full(n, 80.0)] * press_frames + [np.zeros(n)] * rest_after


def taps_of(segmenter: TapSegmenter, frames: list[np.ndarray]) -> list[np.ndarray]:
    return [tap for i, frame in enumerate(frames) if (tap := segmenter.push(frame, at=i / 50)) is not None]


def test_a_two_second_press_is_one_tap_not_two() -> None:
    # The thesis's taps: 2 s presses cut into 100-frame windows starting 5 frames before the onset. The
    # window ends 5 frames before the press does; those last frames must not start a second tap.
    segmenter = TapSegmenter(n_taxels=12, samples=100, pre_samples=5, start_threshold=5)
    taps = taps_of(segmenter, press_stream(100, rest_after=150))
    assert len(taps) == 1
    (tap,) = taps
    assert tap[:, :5].max() == 0 and tap[:, 5:].min() == 80


def test_presses_in_a_row_each_give_one_tap_with_their_onset() -> None:
    segmenter = TapSegmenter(n_taxels=12, samples=100, pre_samples=5, start_threshold=5)
    frames = press_stream(100, rest_after=20) + press_stream(120, rest_before=0, rest_after=20)
    onsets = []
    taps = []
    for i, frame in enumerate(frames):
        if (tap := segmenter.push(frame, at=i / 50)) is not None:
            taps.append(tap)
            onsets.append(segmenter.onset_s)
    assert len(taps) == 2
    assert onsets == [10 / 50, (10 + 100 + 20) / 50]


def test_a_press_under_way_at_start_is_not_cut_into_a_tap() -> None:
    segmenter = TapSegmenter(n_taxels=3, samples=10, pre_samples=2, start_threshold=5)
    frames = [np.full(3, 50.0)] * 4 + [np.zeros(3)] * 5 + [np.full(3, 30.0)] * 10 + [np.zeros(3)] * 3
    taps = taps_of(segmenter, frames)
    assert len(taps) == 1 and taps[0][:, :2].max() == 0 and taps[0][:, 2:].min() == 30


def test_release_needs_the_release_threshold_for_release_samples_frames() -> None:
    segmenter = TapSegmenter(
        n_taxels=1, samples=4, pre_samples=0, start_threshold=5, release_threshold=2, release_samples=2
    )
    # arm, tap of 4 frames, then the pressure hovers at 4 (below start, above release): no re-arming.
    frames = [np.zeros(1)] * 2 + [np.full(1, 9.0)] * 4 + [np.full(1, 4.0)] * 3 + [np.full(1, 9.0)] * 4
    assert len(taps_of(segmenter, frames)) == 1
    segmenter = TapSegmenter(
        n_taxels=1, samples=4, pre_samples=0, start_threshold=5, release_threshold=2, release_samples=2
    )
    frames = [np.zeros(1)] * 2 + [np.full(1, 9.0)] * 4 + [np.full(1, 1.0)] * 2 + [np.full(1, 9.0)] * 4
    assert len(taps_of(segmenter, frames)) == 2


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"part": "palm", "vector_length": 144}, "part palm is taxels 96-191, past the end of a 144-value"),
        ({"pre_samples": 100, "samples": 100}, "pre_samples must be at least 0 and less than samples"),
        (
            {"release_threshold": 9, "start_threshold": 5},
            "release_threshold must not be above start_threshold",
        ),
        ({"convention": "inverted"}, "convention"),
        ({"finger": "index"}, "finger"),
    ],
)
def test_bad_skin_params_fail_at_load_naming_the_field(params: dict[str, object], message: str) -> None:
    # pydantic's ValidationError (a ValueError) wraps the backend's message when a module config loads.
    with pytest.raises(ValueError, match=message):
        SensorBackendConfig(id="yarp", params=params)


def test_segmenter_rejects_bad_arguments() -> None:
    with pytest.raises(ConfigError, match="release_samples"):
        TapSegmenter(n_taxels=1, samples=4, pre_samples=0, start_threshold=5, release_samples=0)
