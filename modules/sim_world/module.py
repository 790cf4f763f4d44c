"""The simulated world (like a Gazebo for this robot): the object, the fingertip pose, and its taps.

The object is geometry (a line, a circle or any polygon, from config); at every pose the true edge angle and
offset follow from the shape (:mod:`perception.world`, the same code the in-process simulation runs).
A tap comes from the nearest class of a dataset (thesis section 4.1.3, "objects built from real tactile
data") or from the synthetic sensor model at the exact pose. The fingertip's offset is kept inside the
dataset's range, as in the thesis. Random draws come from one Generator seeded by ``seed``, one tap at a
time in the order the robot asks, so a run is reproducible and equals the in-process simulation.

A restart does not change the run: after every motion the world checkpoints the fingertip's pose, the
random generator's state, its tap count and clock, the edge set by ``set_edge`` and its last reply
(:meth:`tactile_mw.module.Module.save_state`), so a restarted world draws the same taps the uninterrupted
one would have. A request repeating the last command id (motor command asking again after the world came
back) is answered from that reply, never executed twice.

Ports, all under the module's configured name (``/<name>/...``): the robot service (``robot``, called by
motor command's ``world`` client for its ``sim`` backend), the skin (``skin``, read by tactile sensor's
``world_skin`` input for its ``sim`` backend), the ground truth per tap (``state``) and the simulated clock
(``clock``; 2 s per tap).

Several fingertips. ``fingertips`` lists a finger assembly, the reference fingertip (the robot's pose)
first, each at a fixed offset from it: ``along_mm`` along the edge's outward normal, ``across_mm`` along
the edge (the simulated wrist holds the assembly across the edge, the frame of
:class:`perception.fusion.FingertipOffset` with no axis). Every tap presses them all; each fingertip's
tap comes from its own true edge, drawn in the order listed. With ``skin_layout: fingertip`` fingertip 0
publishes on ``skin`` and fingertip i on ``skin_<i>`` (one skin stream per tactile sensor instance); with
``hand`` one 192-row iCub hand tap goes out on ``hand_skin``, each fingertip in its finger's rows
(:mod:`modules.hand`). One fingertip (the default) draws exactly as before.
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from modules.hand import FINGERTIP_FIRST_ROW, Finger, assemble_hand
from modules.messages import Clock, RobotReply, RobotRequest, SkinTap, WorldState
from perception.dataset import TactileDataset, load_dataset
from perception.defaults import default_dataset_paths
from perception.sensor import FingertipSensor, SensorParams
from perception.world import Circle, DatasetTapSource, Line, Polygon, SensorTapSource, Shape, TapSource, World
from tactile_mw.errors import ModuleError
from tactile_mw.module import Module, ModuleConfig, Output, Service, rpc_command
from tactile_mw.ports import COMMAND, Publisher

log = logging.getLogger("modules.sim_world")

TRUTHS_KEPT = 32
TRUTHS_SAVED = 4  # a restarted world still answers ``truth`` for the taps a controller may be missing


class _Object(BaseModel):
    model_config = ConfigDict(extra="forbid")


class LineObject(_Object):
    kind: Literal["line"] = "line"
    angle_deg: float = Field(default=45.0, description="outward normal of the edge")
    through_mm: tuple[float, float] = (0.0, 0.0)

    def shape(self) -> Shape:
        return Line(self.angle_deg, self.through_mm)


class CircleObject(_Object):
    kind: Literal["circle"] = "circle"
    radius_mm: float = Field(default=20.0, gt=0)
    centre_mm: tuple[float, float] = (0.0, 0.0)

    def shape(self) -> Shape:
        return Circle(self.radius_mm, self.centre_mm)


class PolygonObject(_Object):
    kind: Literal["polygon"] = "polygon"
    vertices_mm: list[tuple[float, float]] = Field(min_length=3)

    def shape(self) -> Shape:
        return Polygon(tuple(self.vertices_mm))


ObjectConfig = Annotated[LineObject | CircleObject | PolygonObject, Field(discriminator="kind")]


class FingertipPlacement(BaseModel):
    """One fingertip of the finger assembly, relative to the reference fingertip (mm)."""

    model_config = ConfigDict(extra="forbid")
    along_mm: float = Field(default=0.0, description="along the edge's outward normal (toward the air)")
    across_mm: float = Field(default=0.0, description="along the edge")
    finger: Finger | None = Field(
        default=None,
        description="hand layout: whose rows it fills (default: index, middle, ring, ... in turn)",
    )


class SimWorldConfig(ModuleConfig):
    object: ObjectConfig = Field(default_factory=CircleObject)
    fingertips: list[FingertipPlacement] = Field(
        default_factory=lambda: [FingertipPlacement()],
        min_length=1,
        description="the finger assembly, the reference fingertip (at the robot's pose, offset 0) first",
    )
    skin_layout: Literal["fingertip", "hand"] = Field(
        default="fingertip", description="one skin port per fingertip, or one 192-taxel iCub hand port"
    )
    test: Path | None = Field(
        default=None, description="dataset the taps come from; default: synthetic test set"
    )
    source: Literal["dataset", "sensor"] = Field(
        default="dataset", description="nearest class, or sensor model"
    )
    seed: int = Field(default=0, description="seed of the world's random draws")
    start_x_mm: float = 0.0
    start_y_mm: float = 0.0

    @model_validator(mode="after")
    def _assembly(self) -> SimWorldConfig:
        first = self.fingertips[0]
        if first.along_mm != 0.0 or first.across_mm != 0.0:
            raise ValueError(
                "fingertips: the first is the reference fingertip, at along_mm 0 and across_mm 0"
            )
        if self.skin_layout == "hand":
            if len(self.fingertips) > len(FINGERTIP_FIRST_ROW):
                raise ValueError(f"fingertips: a hand has five fingertips, got {len(self.fingertips)}")
            fingers = self.fingers()
            if len(set(fingers)) != len(fingers):
                raise ValueError(f"fingertips: each finger of the hand holds one fingertip, got {fingers}")
        if len(self.fingertips) > 5:
            raise ValueError(f"fingertips: at most five (a hand's), got {len(self.fingertips)}")
        return self

    def fingers(self) -> list[str]:
        """The hand finger of each fingertip: as configured, else the next free one in hand order."""
        free = [name for name in FINGERTIP_FIRST_ROW if name not in {f.finger for f in self.fingertips}]
        return [f.finger if f.finger is not None else free.pop(0) for f in self.fingertips]


class SimWorld(Module[SimWorldConfig]):
    """Holds the object and the fingertip; answers the robot, publishes taps and ground truth."""

    config_model = SimWorldConfig
    default_name = "sim_world"

    robot = Service(RobotRequest, RobotReply, handler="on_robot")
    skin = Output(SkinTap, "skin", qos=COMMAND)
    # A finger assembly's further fingertips, one stream each, or a whole hand's skin in one.
    skin_1 = Output(SkinTap, "skin_1", qos=COMMAND)
    skin_2 = Output(SkinTap, "skin_2", qos=COMMAND)
    skin_3 = Output(SkinTap, "skin_3", qos=COMMAND)
    skin_4 = Output(SkinTap, "skin_4", qos=COMMAND)
    hand_skin = Output(SkinTap, "hand_skin", qos=COMMAND)
    state = Output(WorldState, "state", qos=COMMAND)
    clock = Output(Clock, "clock")

    def on_start(self) -> None:
        dataset = load_dataset(self.config.test or default_dataset_paths()[1])
        self.dataset = dataset
        self.world = World.for_dataset(self.config.object.shape(), dataset)
        self.rng = np.random.default_rng(self.config.seed)
        self.source = self._source(dataset)
        self.pose = np.array([self.config.start_x_mm, self.config.start_y_mm], dtype=np.float64)
        self.taps_done = 0
        self.sim_time_s = 0.0
        self.tap_duration_s = dataset.n_samples / dataset.sample_rate_hz
        self.edge_deg: float | None = None
        self.last_command_id = 0
        self.last_reply: RobotReply | None = None
        self.truths: OrderedDict[int, WorldState] = OrderedDict()
        saved = self.restored_state()
        if saved:
            self._restore(saved)
        # The further skin streams of a finger assembly (declared, so an application can connect them).
        extra = [self.skin_1, self.skin_2, self.skin_3, self.skin_4]
        self.skin_streams: list[Publisher[SkinTap]] = (
            [self.hand_skin]
            if self.config.skin_layout == "hand"
            else extra[: len(self.config.fingertips) - 1]
        )

    def _fingertip_taps(self, angle: float, offset: float) -> list[np.ndarray]:
        """Every fingertip's tap, the reference's (at ``angle``, ``offset``) first, drawn in order."""
        taps = [self.source.tap(angle, offset, self.rng)]
        theta = np.deg2rad(angle)
        normal, along_edge = (
            np.array([np.cos(theta), np.sin(theta)]),
            np.array([-np.sin(theta), np.cos(theta)]),
        )
        for placement in self.config.fingertips[1:]:
            where = self.pose + placement.along_mm * normal + placement.across_mm * along_edge
            taps.append(self.source.tap(*self.world.true_edge(where), self.rng))
        return taps

    def _source(self, dataset: TactileDataset) -> TapSource:
        if self.config.source == "dataset":
            return DatasetTapSource(dataset)
        sensor = FingertipSensor(SensorParams(), rng=np.random.default_rng(self.config.seed))
        return SensorTapSource(sensor)

    def _restore(self, saved: dict[str, Any]) -> None:
        self.pose = np.array(saved["pose_mm"], dtype=np.float64)
        self.rng.bit_generator.state = saved["rng"]
        self.taps_done = int(saved["taps"])
        self.sim_time_s = float(saved["sim_time_s"])
        if saved.get("edge_deg") is not None:
            self.set_edge(repr(saved["edge_deg"]))
        self.last_command_id = int(saved.get("last_command_id", 0))
        if saved.get("last_reply") is not None:
            self.last_reply = RobotReply.model_validate(saved["last_reply"])
        for item in saved.get("truths", []):
            state = WorldState.model_validate(item)
            self.truths[state.command_id] = state
        log.info("restored the world after %d taps at (%.2f, %.2f) mm", self.taps_done, *self.pose)

    def _checkpoint(self) -> None:
        last_reply = self.last_reply.model_dump(mode="json") if self.last_reply is not None else None
        self.save_state(
            {
                "pose_mm": [float(self.pose[0]), float(self.pose[1])],
                "rng": self.rng.bit_generator.state,
                "taps": self.taps_done,
                "sim_time_s": self.sim_time_s,
                "edge_deg": self.edge_deg,
                "last_command_id": self.last_command_id,
                "last_reply": last_reply,
                "truths": [t.model_dump(mode="json") for t in list(self.truths.values())[-TRUTHS_SAVED:]],
            }
        )

    def on_robot(self, request: RobotRequest) -> RobotReply:
        """Execute a motion exactly as :func:`perception.exploration.perceive_in_world` does."""
        if request.command_id and request.command_id == self.last_command_id and self.last_reply is not None:
            # Asked again (the reply was lost to a crash or a timeout): already executed, answer the same.
            return self.last_reply
        if request.to_x_mm is not None and request.to_y_mm is not None:
            self.pose = np.array([request.to_x_mm, request.to_y_mm], dtype=np.float64)
        elif request.distance_mm != 0.0:
            self.pose = self.world.move(self.pose, request.distance_mm, request.direction_deg)[0]
        x, y = float(self.pose[0]), float(self.pose[1])
        reply = RobotReply(x_mm=x, y_mm=y, tapped=request.tap)
        self.last_command_id = request.command_id
        self.last_reply = reply
        if request.tap:
            self._tap(request.command_id)
        else:
            self._checkpoint()
        return reply

    def _tap(self, command_id: int) -> None:
        angle, offset = self.world.true_edge(self.pose)
        taps = self._fingertip_taps(angle, offset)
        self.taps_done += 1
        self.sim_time_s += self.tap_duration_s
        # Pinned at the air-side limit of the dataset's range means the fingertip has left the object.
        on_object = bool(offset < self.world.offset_limits_mm[1])
        x, y = float(self.pose[0]), float(self.pose[1])
        truth = WorldState(
            command_id=command_id,
            x_mm=x,
            y_mm=y,
            true_angle_deg=angle,
            true_offset_mm=offset,
            on_object=on_object,
            taps=self.taps_done,
            sim_time_s=self.sim_time_s,
        )
        self.truths[command_id] = truth
        while len(self.truths) > TRUTHS_KEPT:
            self.truths.popitem(last=False)
        # Saved before the tap goes out: a world restarted after it never draws it again.
        self._checkpoint()
        # Truth first: a controller matching it to the decision this tap causes never waits for it.
        self.state.publish(truth.model_copy())
        self.clock.publish(Clock(sim_time_s=self.sim_time_s))
        rate = self.dataset.sample_rate_hz
        if self.config.skin_layout == "hand":
            hand = assemble_hand(dict(zip(self.config.fingers(), taps, strict=True)), self.dataset.n_samples)
            self.skin_streams[0].publish(SkinTap(taxels=hand, command_id=command_id, sample_rate_hz=rate))
            return
        streams = [self.skin, *self.skin_streams]
        for stream, taxels in zip(streams, taps, strict=True):
            stream.publish(
                SkinTap(taxels=np.ascontiguousarray(taxels), command_id=command_id, sample_rate_hz=rate)
            )

    @rpc_command("outline", "the object's boundary as [[x, y], ...] (mm)")
    def outline(self) -> list[list[float]]:
        return [[float(x), float(y)] for x, y in self.world.shape.outline()]

    @rpc_command("set_edge", "set_edge ANGLE_DEG: make the object a straight edge through the origin")
    def set_edge(self, angle_deg: str) -> float:
        try:
            angle = float(angle_deg)
        except ValueError:
            raise ModuleError(f"set_edge needs an angle in degrees, got {angle_deg!r}") from None
        self.world = World(Line(angle), self.world.edge_offset_mm, self.world.offset_limits_mm)
        self.edge_deg = angle
        return angle

    @rpc_command("truth", "truth COMMAND_ID: the true edge of a recent tap (for a controller that missed it)")
    def truth(self, command_id: str) -> dict[str, Any]:
        try:
            state = self.truths.get(int(command_id))
        except ValueError:
            raise ModuleError(f"truth needs a command id (an integer), got {command_id!r}") from None
        if state is None:
            raise ModuleError(
                f"no truth kept for command {command_id} (the last {TRUTHS_KEPT} taps are kept)"
            )
        return state.model_dump(mode="json")

    @rpc_command("pose", "the fingertip's pose and the true edge there")
    def where(self) -> dict[str, float]:
        angle, offset = self.world.true_edge(self.pose)
        return {
            "x_mm": float(self.pose[0]),
            "y_mm": float(self.pose[1]),
            "angle_deg": angle,
            "offset_mm": offset,
        }

    def status(self) -> dict[str, Any]:
        return {"taps": self.taps_done, "sim_time_s": self.sim_time_s, "object": self.config.object.kind}
