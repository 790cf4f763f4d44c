"""The perception episode: the per-tap protocol in one place, and the documented example."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from perception.bayes import Perceiver
from perception.dataset import TactileDataset
from perception.episode import PerceptionEpisode, PerceptionSettings, fixation_target_mm
from perception.infogain import InformationGainPolicy
from perception.model import MeasurementModel
from perception.policies import active_move, circular_error_deg
from perception.strategies import StrategyConfig
from tactile_mw.errors import ConfigError

DOCS = Path(__file__).resolve().parents[2] / "docs" / "perception-library.md"


@pytest.fixture(scope="module")
def model(setup) -> MeasurementModel:  # type: ignore[no-untyped-def]
    return setup[0]


@pytest.fixture(scope="module")
def test_set(setup) -> TactileDataset:  # type: ignore[no-untyped-def]
    return setup[1]


def _tap(test: TactileDataset, angle: int, position: int, which: int = 0) -> np.ndarray:
    return test.taps[angle, position * test.taps_per_position + which]


def test_active_tap_asks_for_the_fixation_move_and_shifts_the_belief(model, test_set) -> None:  # type: ignore[no-untyped-def]
    target = fixation_target_mm(model, test_set.edge_offset_mm)
    episode = PerceptionEpisode(model, PerceptionSettings(0.999999, "active", target))
    episode.begin()
    tap = _tap(test_set, 3, 1)
    outcome = episode.tap(tap)
    # The same tap on a bare perceiver: the episode's move is eq. 3.12's, and its belief is shifted by it.
    reference = Perceiver(model)
    reference.update(tap)
    perceived = reference.decision(0.999999)
    assert outcome.kind == "reposition" and not outcome.decided and outcome.taps == 1
    assert outcome.move_mm == pytest.approx(active_move(perceived.position_mm, target))
    assert outcome.move_mm != 0.0
    np.testing.assert_allclose(outcome.position_marginal, reference.position_marginal)
    reference.shift_position(outcome.move_mm)
    np.testing.assert_allclose(episode.perceiver.position_marginal, reference.position_marginal)


def test_passive_tap_stays_and_the_cap_decides(model, test_set) -> None:  # type: ignore[no-untyped-def]
    episode = PerceptionEpisode(model, PerceptionSettings(0.999999, "passive", max_taps=3))
    episode.begin()
    kinds = [episode.tap(_tap(test_set, 0, 0, i)).kind for i in range(2)]
    last = episode.tap(_tap(test_set, 0, 0, 2))
    assert kinds == ["tap_again", "tap_again"]
    assert last.decided and last.capped and last.taps == 3 and last.move_mm == 0.0
    episode.begin()
    assert episode.taps == 0


def test_threshold_zero_decides_on_the_first_tap_and_settings_change_between_taps(model, test_set) -> None:  # type: ignore[no-untyped-def]
    episode = PerceptionEpisode(model, PerceptionSettings(0.999999, "active"))
    episode.begin()
    assert not episode.tap(_tap(test_set, 5, 3)).decided
    episode.configure(threshold=0.0)
    decided = episode.tap(_tap(test_set, 5, 3, 1))
    assert decided.decided and not decided.capped and decided.decision == decided.perceived
    with pytest.raises(ConfigError, match="mode"):
        episode.configure(mode="sideways")


def test_strategy_owns_the_prior(model) -> None:  # type: ignore[no-untyped-def]
    episode = PerceptionEpisode(model, PerceptionSettings(0.9), strategy=StrategyConfig("smc1", 0.5, 1))
    with pytest.raises(ConfigError, match="prior"):
        episode.begin(prior=np.ones(model.class_shape))
    episode.restart()
    assert episode.taps == 0


def test_information_gain_policy_chooses_the_move(model, test_set) -> None:  # type: ignore[no-untyped-def]
    policy = InformationGainPolicy(model)
    episode = PerceptionEpisode(model, PerceptionSettings(0.999999, "active"), policy=policy)
    episode.begin()
    tap = _tap(test_set, 2, 4)
    outcome = episode.tap(tap)
    reference = Perceiver(model)
    reference.update(tap)
    assert outcome.kind == "reposition" and outcome.move_mm == policy.move(reference)


def _documented_example() -> str:
    text = DOCS.read_text()
    section = text[text.index("### Driving a perception: the episode") :]
    match = re.search(r"```python\n(.*?)```", section, re.S)
    assert match is not None, "the episode section has no python example"
    return match.group(1)


@pytest.mark.slow
def test_the_documented_episode_example_runs() -> None:
    namespace: dict[str, object] = {}
    exec(compile(_documented_example(), str(DOCS), "exec"), namespace)
    outcome = namespace["outcome"]
    model = namespace["model"]
    assert getattr(outcome, "decided", False)
    decision = outcome.decision  # type: ignore[attr-defined]
    true_angle = float(model.angles_deg[namespace["angle"]])  # type: ignore[attr-defined,index]
    assert float(circular_error_deg(decision.angle_deg, true_angle)) <= 10.0
