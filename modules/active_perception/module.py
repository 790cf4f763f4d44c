"""Active perception: the perception library's sequential Bayes loop over incoming taps.

After each tap it publishes the belief (angle and position marginals) and a :class:`Decision`: ``decided``
when the chosen marginal crosses the belief threshold (eq. 3.10) or the tap budget is spent; otherwise
``reposition`` (active: move by ``x_target - x_map`` along the perceived normal, eq. 3.12) or
``tap_again`` (passive). When it asks for a move it shifts its own belief by that move, the prediction step
that keeps the prior consistent with where the fingertip will be. The model is trained at start from the
configured training set (default: the synthetic one, generated on first use). The per-tap protocol is
:class:`perception.episode.PerceptionEpisode`'s, the one the in-process loops drive; this module turns its
outcomes into messages.

A restarted process goes on at the step it was at (checkpointed after each decision), so steps are numbered
without repeats across a crash. The evidence of the step under way and a strategy's experience (SMC1/SMC2)
are not kept: that step starts again from the prior.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field

from modules.messages import Belief, Decision, Tap
from perception.bayes import Perceiver
from perception.calibration import load_calibration
from perception.curvature import CurvatureEstimator
from perception.dataset import load_dataset
from perception.defaults import default_dataset_paths
from perception.episode import DEFAULT_MAX_TAPS, PerceptionEpisode, PerceptionSettings, fixation_target_mm
from perception.fusion import FingertipOffset, FusedPerceiver
from perception.infogain import InformationGainPolicy
from perception.model import MeasurementModel
from perception.strategies import Assessment, Strategy, StrategyConfig
from tactile_mw.module import Input, Module, ModuleConfig, Output, rpc_command
from tactile_mw.ports import COMMAND, Fifo


class ActivePerceptionConfig(ModuleConfig):
    train: Path | None = Field(
        default=None, description="training dataset (.npz); default: the synthetic one"
    )
    calibration: Path | None = Field(
        default=None,
        description="a file of `tmw dataset calibrate TRAIN`: histogram bins and floor, fixation point "
        "and tap cap (target_mm and max_taps given here win)",
    )
    mode: Literal["passive", "active"] = "active"
    repositioning: Literal["fixation", "infogain"] = Field(
        default="fixation",
        description="active moves: to the fixation point (eq. 3.12) or by information gain",
    )
    threshold: float = Field(default=0.9, ge=0, le=1, description="belief threshold of eq. 3.10")
    target_mm: float | None = Field(
        default=None, description="fixation offset; default: the edge under the centre"
    )
    max_taps: int = Field(default=DEFAULT_MAX_TAPS, ge=1, description="decide anyway after this many taps")
    decide_on: Literal["angle", "position"] = "angle"
    strategy: Literal["none", "smc1", "smc2"] = Field(
        default="none", description="experience across exploration steps: SMC1 weighted prior, SMC2 posterior"
    )
    alpha: Annotated[float, Field(ge=0, le=1)] | Literal["adaptive"] = Field(
        default=0.0, description="confidence in the forward model, or 'adaptive' (thesis chapter 6)"
    )
    delta: int | Literal["adaptive"] | None = Field(
        default=None, description="forward-model shift in angle classes per step; default: known, or adaptive"
    )
    assessment: Assessment = Field(
        default="evidence",
        description="how an adaptive alpha judges the predictions: evidence (ours), or the rejected readings "
        "posterior and as-written, to compare (docs/perception-library.md)",
    )
    fingertips: list[float | FingertipOffset] = Field(
        default_factory=list,
        description="several fingertips, the reference's (0) first: each one's offset along the edge normal "
        "(mm), or {along_mm, across_mm}; a tap then stacks their taxels in this order and their "
        "likelihoods are fused",
    )
    curvature_per_mm: Annotated[float, Field(allow_inf_nan=False)] | Literal["estimated"] = Field(
        default=0.0,
        description="the edge's curvature (1/R; negative: concave) for fingertips side by side along it "
        "(across_mm): each one sees the edge turned by its displacement times this; 0: a straight edge; "
        "'estimated': from the decisions so far (perception.curvature), straight until four steps are in",
    )


class ActivePerception(Module[ActivePerceptionConfig]):
    """Accumulates evidence tap by tap; decides, or asks to reposition or tap again."""

    config_model = ActivePerceptionConfig
    default_name = "active_perception"
    runtime_params = ("threshold", "mode", "max_taps")

    default_connections = {"taps": "tactile_sensor/taps"}
    taps = Input(Tap, buffering=Fifo(64), handler="on_tap")
    belief = Output(Belief, "belief")
    decision = Output(Decision, "decision", qos=COMMAND)

    def on_start(self) -> None:
        train = load_dataset(self.config.train or default_dataset_paths()[0])
        calibration = (
            None if self.config.calibration is None else load_calibration(self.config.calibration, train)
        )
        if calibration is None:
            self.model = MeasurementModel.from_dataset(train)
            calibrated_target = fixation_target_mm(self.model, train.edge_offset_mm)
        else:
            self.model = calibration.build_model(train)
            calibrated_target = calibration.target_position_mm
            if "max_taps" not in self.config.model_fields_set:
                self.config.max_taps = calibration.max_taps
        self.target_mm = self.config.target_mm if self.config.target_mm is not None else calibrated_target
        offsets = [
            tip if isinstance(tip, FingertipOffset) else FingertipOffset(tip)
            for tip in self.config.fingertips
        ]
        estimated = self.config.curvature_per_mm == "estimated"
        self.curvature = CurvatureEstimator(edge_offset_mm=train.edge_offset_mm) if estimated else None
        perceiver = (
            FusedPerceiver(
                self.model,
                offsets,
                decide_on=self.config.decide_on,
                curvature_per_mm=0.0 if estimated else float(self.config.curvature_per_mm),
            )
            if offsets
            else Perceiver(self.model, decide_on=self.config.decide_on)
        )
        self.strategy = Strategy(
            self.model,
            StrategyConfig(
                strategy=self.config.strategy,
                alpha=self.config.alpha,
                delta_classes=self.config.delta,
                assessment=self.config.assessment,
            ),
            decide_on=self.config.decide_on,
        )
        self.episode = PerceptionEpisode(
            self.model,
            self._settings(),
            perceiver=perceiver,
            strategy=self.strategy,
            policy=InformationGainPolicy(self.model) if self.config.repositioning == "infogain" else None,
        )
        self.episode.begin()
        saved: dict[str, Any] = self.restored_state() or {}
        self.step = int(saved.get("step", 0))
        self.decisions = int(saved.get("decisions", 0))

    def _settings(self) -> PerceptionSettings:
        return PerceptionSettings(
            threshold=self.config.threshold,
            mode=self.config.mode,
            target_position_mm=self.target_mm,
            max_taps=self.config.max_taps,
            decide_on=self.config.decide_on,
        )

    @property
    def perceiver(self) -> Perceiver:
        return self.episode.perceiver

    def on_set(self, param: str, value: Any) -> None:
        self.episode.settings = self._settings()

    @rpc_command("reset", "forget the evidence of the current step")
    def reset(self) -> int:
        self.episode.begin()
        return self.step

    @rpc_command("restart", "a new exploration: forget the current step and the strategy's experience")
    def restart(self) -> int:
        self.episode.restart()
        if self.curvature is not None:
            self.curvature.reset()
            self._fuse_for_curvature(self.curvature.curvature_per_mm)
        return self.step

    def _fuse_for_curvature(self, curvature_per_mm: float) -> None:
        perceiver = self.episode.perceiver
        if isinstance(perceiver, FusedPerceiver):
            perceiver.set_curvature(curvature_per_mm)

    def on_tap(self, tap: Tap) -> None:
        outcome = self.episode.tap(tap.taxels)
        self.belief.publish(
            Belief(
                step=self.step,
                taps=outcome.taps,
                angle_marginal=outcome.angle_marginal,
                position_marginal=outcome.position_marginal,
            )
        )
        decision = outcome.decision
        fields: dict[str, Any] = {
            "step": self.step,
            "taps": outcome.taps,
            "angle_deg": decision.angle_deg,
            "position_mm": decision.position_mm,
            "angle_belief": min(float(outcome.angle_marginal.max()), 1.0),
            "position_belief": min(float(outcome.position_marginal.max()), 1.0),
            "command_id": tap.command_id,
        }
        if not outcome.decided:
            self.decision.publish(Decision(kind=outcome.kind, move_mm=outcome.move_mm, **fields))
            return
        self.decisions += 1
        self.step += 1
        # Saved before it goes out: a restarted process never numbers a step twice.
        self.save_state({"step": self.step, "decisions": self.decisions})
        self.decision.publish(Decision(kind="decided", **fields))
        if self.curvature is not None:
            self._fuse_for_curvature(
                self.curvature.add(tap.x_mm, tap.y_mm, decision.angle_deg, decision.position_mm)
            )
        self.episode.begin()

    def status(self) -> dict[str, Any]:
        return {
            "step": self.step,
            "taps_this_step": self.episode.taps,
            "decisions": self.decisions,
            "model_mb": round(self.model.nbytes / 1e6, 2),
            "histogram": {"bins": self.model.n_bins, "floor": self.model.floor},
            "target_mm": self.target_mm,
            "max_taps": self.config.max_taps,
            "strategy": self.strategy.config.describe(),
            "alpha_next": self.strategy.alpha,
            "delta_classes": self.strategy.delta_classes,
            "curvature_per_mm": (
                self.config.curvature_per_mm if self.curvature is None else self.curvature.curvature_per_mm
            ),
        }
