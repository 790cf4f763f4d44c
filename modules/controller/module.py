"""Controller: runs the experiment and ends it.

Experiments:

- ``contour_following`` (Algorithm 2): starts the exploration at the start pose, then after every decision
  tells action generation to proceed or stop. It ends when the contour closes (the fingertip is back near
  the start after travelling ``min_path_mm``), the step budget is spent, the fingertip leaves the object
  for ``off_object_steps`` decisions in a row, or motor command refuses a move (workspace).
- ``edge_detection`` (Algorithm 1): one decision on the position belief from the start pose.
- ``collect_dataset`` (thesis section 3.3): taps the simulated object at every angle and offset and writes
  a dataset in the project's format.

Results go to ``out`` (written atomically): ``results.json`` and a PNG of the traced contour over the
object when the world can describe it.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import logging
import math
import os
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field

from modules.messages import Decision, MotorState, MoveCommand, StepControl, Tap, WorldState
from perception.policies import circular_error_deg
from tactile_mw.errors import RpcError
from tactile_mw.module import Command, CommandReply, Input, Module, ModuleConfig, Output
from tactile_mw.ports import COMMAND, Fifo

log = logging.getLogger("modules.controller")

WORLD = "sim_world"
TRUTH_WAIT_S = 2.0


def write_atomically(path: Path, data: bytes) -> None:
    """Write ``data`` so that ``path`` is either the old file or the whole new one, never half of it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


@dataclass
class StepRecord:
    step: int
    taps: int
    x_mm: float
    y_mm: float
    perceived_angle_deg: float
    perceived_position_mm: float
    true_angle_deg: float | None = None
    true_position_mm: float | None = None
    on_object: bool | None = None
    angle_error_deg: float | None = None
    position_error_mm: float | None = None


class CollectConfig(ModuleConfig):
    """The data-collection protocol's grid (defaults: the thesis's 72 x 90 taps)."""

    n_angles: int = Field(default=72, ge=1)
    n_taps: int = Field(default=90, ge=1)
    offset_step_mm: float = Field(default=0.2, gt=0)
    taps_per_position: int = Field(default=5, ge=1)
    edge_offset_mm: float | None = Field(
        default=None, description="offset at which the edge is under the centre"
    )


class ControllerConfig(ModuleConfig):
    period_s: float | None = 0.05
    experiment: Literal["contour_following", "edge_detection", "collect_dataset"] = "contour_following"
    out: Path = Path("runs/latest")
    start_x_mm: float = 0.0
    start_y_mm: float = 0.0
    max_steps: int = Field(default=200, ge=1)
    min_path_mm: float = Field(default=10.0, ge=0, description="path length before the contour may close")
    close_distance_mm: float = Field(default=2.5, gt=0, description="distance to the start that closes it")
    off_object_steps: int = Field(default=3, ge=1)
    peers: list[str] = Field(
        default_factory=lambda: ["tactile_sensor", "active_perception", "action_generation", "motor_command"],
        description="modules that must be alive before the experiment starts",
    )
    start_timeout_s: float = Field(default=60.0, gt=0)
    plot: bool = True
    ground_truth: bool = Field(default=True, description="a simulated world reports the true edge per tap")
    stall_s: float = Field(
        default=5.0,
        ge=0,
        description="no progress for this long: re-send the last word and tap again (0: off)",
    )
    collect: CollectConfig = Field(default_factory=CollectConfig)


class Controller(Module[ControllerConfig]):
    """Owns the experiment's state; starts it, gates each exploration step, ends it, writes the results."""

    config_model = ControllerConfig
    default_name = "controller"

    decisions = Input(Decision, "/active_perception/decision", buffering=Fifo(256), handler="on_decision")
    world = Input(WorldState, "/sim_world/state", buffering=Fifo(1024), handler="on_world")
    motor = Input(MotorState, "/motor_command/state", buffering=Fifo(1024), handler="on_motor")
    taps = Input(Tap, "/tactile_sensor/taps", buffering=Fifo(1024), handler="on_tap")
    control = Output(StepControl, "control", qos=COMMAND)
    moves = Output(MoveCommand, "/motor_command/commands", qos=COMMAND)

    def on_start(self) -> None:
        self.started = False
        self.finished = False
        self.began_at = time.monotonic()
        self.truth: dict[int, WorldState] = {}
        self.path: list[tuple[float, float]] = []
        self.records: list[StepRecord] = []
        self.waiting: list[Decision] = []
        self.waiting_since = 0.0
        self.tap_poses: dict[int, tuple[float, float]] = {}
        self.last_progress = time.monotonic()
        self.last_control: StepControl | None = None
        self.stalls = 0
        self.off_object_run = 0
        self.client = self.node.rpc_client(  # type: ignore[union-attr]
            "/action_generation/rpc", Command, CommandReply, timeout=5.0
        )
        self.world_client = self.node.rpc_client(f"/{WORLD}/rpc", Command, CommandReply, timeout=5.0)  # type: ignore[union-attr]
        self.collected: list[np.ndarray] = []
        self.collect_plan: list[tuple[int, int]] = []
        self.next_command = 1

    # -- starting -----------------------------------------------------------------------------------
    def update(self) -> None:
        if self.started and not self.finished and self.config.stall_s:
            self._recover_from_stall()
        if self.waiting and time.monotonic() - self.waiting_since > TRUTH_WAIT_S:
            # Whatever did not arrive in time will not come: score the decision with what is known.
            self._decided(self.waiting.pop(0))
            self.waiting_since = time.monotonic()
        if self.started or self.finished:
            return
        if not self._peers_alive():
            if time.monotonic() - self.began_at > self.config.start_timeout_s:
                self.finish(False, f"peers {', '.join(self.config.peers)} not all alive", exit_code=1)
            return
        self.started = True
        self.last_progress = time.monotonic()
        if self.config.experiment == "collect_dataset":
            self._start_collection()
            return
        reply = self.client.call(
            Command(command="start", args=[repr(self.config.start_x_mm), repr(self.config.start_y_mm)])
        )
        if not reply.ok:
            self.finish(False, f"action generation refused to start: {reply.text}", exit_code=1)

    def _recover_from_stall(self) -> None:
        """A message lost to a crash or a network outage must not stop the experiment for ever."""
        if time.monotonic() - self.last_progress < self.config.stall_s:
            return
        self.last_progress = time.monotonic()
        self.stalls += 1
        if self.config.experiment == "collect_dataset":
            log.warning("no tap for %.1f s: asking for this position's tap again", self.config.stall_s)
            self._collect_next()
            return
        log.warning(
            "no progress for %.1f s: re-sending the last step control and asking for a tap",
            self.config.stall_s,
        )
        if self.last_control is not None:
            self.control.publish(self.last_control.model_copy())
        with contextlib.suppress(RpcError):  # action generation may be restarting; the next stall tries again
            self.client.call(Command(command="resume"))

    def _peers_alive(self) -> bool:
        from tactile_mw.discovery import list_alive

        node = self.node
        if node is None:
            return False
        alive = list_alive(node.session, node.namespace, timeout=1.0)
        return all(peer in alive for peer in self.config.peers)

    # -- what the world and the robot say -------------------------------------------------------------
    def on_world(self, state: WorldState) -> None:
        self.last_progress = time.monotonic()
        self.truth[state.command_id] = state
        self._release_ready()

    def on_motor(self, state: MotorState) -> None:
        self.last_progress = time.monotonic()
        if state.status == "tapped":
            self.path.append((state.x_mm, state.y_mm))
            self.tap_poses[state.command_id] = (state.x_mm, state.y_mm)
            self._release_ready()
        elif state.status in ("refused", "stopped", "withdrawn") and self.started and not self.finished:
            self.finish(False, f"motor command {state.status} command {state.command_id}: {state.detail}")

    # -- contour following and edge detection ---------------------------------------------------------
    def on_decision(self, decision: Decision) -> None:
        self.last_progress = time.monotonic()
        if self.finished or decision.kind != "decided":
            return
        # The robot's pose for this tap, and the world's truth, travel other ways and may come later.
        self.waiting.append(decision)
        if len(self.waiting) == 1:
            self.waiting_since = time.monotonic()
        self._release_ready()

    def _ready(self, decision: Decision) -> bool:
        has_pose = decision.command_id in self.tap_poses
        return has_pose and (not self.config.ground_truth or decision.command_id in self.truth)

    def _release_ready(self) -> None:
        while self.waiting and not self.finished and self._ready(self.waiting[0]):
            self._decided(self.waiting.pop(0))
            self.waiting_since = time.monotonic()

    def _decided(self, decision: Decision) -> None:
        x, y = self.tap_poses.get(
            decision.command_id,
            self.path[-1] if self.path else (self.config.start_x_mm, self.config.start_y_mm),
        )
        record = StepRecord(
            step=decision.step,
            taps=decision.taps,
            x_mm=x,
            y_mm=y,
            perceived_angle_deg=decision.angle_deg,
            perceived_position_mm=decision.position_mm,
        )
        truth = self.truth.get(decision.command_id)
        if truth is not None:
            record.true_angle_deg = truth.true_angle_deg
            record.true_position_mm = truth.true_offset_mm
            record.on_object = truth.on_object
            record.angle_error_deg = float(circular_error_deg(decision.angle_deg, truth.true_angle_deg))
            record.position_error_mm = abs(decision.position_mm - truth.true_offset_mm)
        self.records.append(record)
        reason = self._end_reason(record)
        self.last_control = StepControl(step=decision.step, proceed=reason is None, reason=reason or "")
        self.control.publish(self.last_control)
        if reason is not None:
            self.finish(reason.startswith(("contour closed", "edge detected")), reason)

    def _end_reason(self, record: StepRecord) -> str | None:
        if self.config.experiment == "edge_detection":
            return f"edge detected after {record.taps} taps"
        if record.on_object is False:
            self.off_object_run += 1
            if self.off_object_run >= self.config.off_object_steps:
                return f"the fingertip left the object for {self.off_object_run} steps"
        else:
            self.off_object_run = 0
        if len(self.records) >= 3:
            travelled = _path_length([(r.x_mm, r.y_mm) for r in self.records])
            back = math.dist((record.x_mm, record.y_mm), (self.records[0].x_mm, self.records[0].y_mm))
            if travelled >= self.config.min_path_mm and back <= self.config.close_distance_mm:
                return f"contour closed after {len(self.records)} steps"
        if len(self.records) >= self.config.max_steps:
            return f"step budget of {self.config.max_steps} spent"
        return None

    # -- data collection ------------------------------------------------------------------------------
    def _start_collection(self) -> None:
        c = self.config.collect
        self.collect_plan = [(a, t) for a in range(c.n_angles) for t in range(c.n_taps)]
        self.collected = []
        self._collect_next()

    def _collect_geometry(self) -> tuple[float, float]:
        c = self.config.collect
        edge = c.edge_offset_mm if c.edge_offset_mm is not None else (c.n_taps - 1) * c.offset_step_mm / 2
        return 360.0 / c.n_angles, edge

    def _collect_next(self) -> None:
        index = len(self.collected)
        if index >= len(self.collect_plan):
            self._write_dataset()
            return
        angle_index, tap_index = self.collect_plan[index]
        angle_step, edge = self._collect_geometry()
        angle = angle_index * angle_step
        if tap_index == 0:
            reply = self.world_client.call(Command(command="set_edge", args=[repr(angle)]))
            if not reply.ok:
                self.finish(False, f"the world cannot set the edge angle: {reply.text}", exit_code=1)
                return
        # The fingertip sits at signed distance (offset - edge) from the edge, along the outward normal.
        distance = tap_index * self.config.collect.offset_step_mm - edge
        theta = math.radians(angle)
        self.moves.publish(
            MoveCommand(
                command_id=self.next_command,
                to_x_mm=distance * math.cos(theta),
                to_y_mm=distance * math.sin(theta),
                purpose="tap",
            )
        )
        self.next_command += 1

    def on_tap(self, tap: Tap) -> None:
        if self.config.experiment != "collect_dataset" or self.finished or not self.started:
            return
        if tap.command_id != self.next_command - 1:
            return  # a late tap of a command given up on and asked again
        self.collected.append(np.array(tap.taxels, dtype=np.uint8))
        self._collect_next()

    def _write_dataset(self) -> None:
        from perception.dataset import TactileDataset, save_dataset

        c = self.config.collect
        angle_step, edge = self._collect_geometry()
        taps = np.stack(self.collected).reshape(c.n_angles, c.n_taps, *self.collected[0].shape)
        dataset = TactileDataset(
            taps=taps,
            angles_deg=np.arange(c.n_angles, dtype=np.float64) * angle_step,
            offsets_mm=np.arange(c.n_taps, dtype=np.float64) * c.offset_step_mm,
            taps_per_position=c.taps_per_position,
            sample_rate_hz=50.0,
        )
        path = save_dataset(dataset, self.config.out / "dataset.npz")
        self.finish(True, f"collected {len(self.collected)} taps into {path} (edge at {edge:g} mm)")

    # -- the end --------------------------------------------------------------------------------------
    def finish(self, completed: bool, reason: str, exit_code: int = 0) -> None:
        if self.finished:
            return
        self.finished = True
        with contextlib.suppress(RpcError):  # action generation may be gone already; the run is over anyway
            self.client.call(Command(command="halt"))
        self.results = self._results(completed, reason)
        out = self.config.out
        write_atomically(out / "results.json", json.dumps(self.results, indent=2).encode())
        if self.config.plot and self.config.experiment != "collect_dataset":
            self._plot(out / "contour.png")
        self.request_stop(reason, exit_code=exit_code)

    def _results(self, completed: bool, reason: str) -> dict[str, Any]:
        scored = [r for r in self.records if r.angle_error_deg is not None]

        def mean(values: list[float]) -> float | None:
            return float(np.mean(values)) if values else None

        return {
            "experiment": self.config.experiment,
            "completed": completed,
            "reason": reason,
            "steps": [asdict(r) for r in self.records],
            "angle_error_deg": mean([r.angle_error_deg for r in scored if r.angle_error_deg is not None]),
            "position_error_mm": mean(
                [r.position_error_mm for r in scored if r.position_error_mm is not None]
            ),
            "reaction_time_taps": mean([float(r.taps) for r in self.records]),
            "total_taps": sum(r.taps for r in self.records),
            "path": [list(p) for p in self.path],
            "duration_s": round(time.monotonic() - self.began_at, 3),
            "stalls_recovered": self.stalls,
        }

    def _plot(self, path: Path) -> None:
        outline: list[list[float]] = []
        try:
            reply = self.world_client.call(Command(command="outline"))
            if reply.ok and isinstance(reply.data, list):
                outline = reply.data
        except RpcError:
            outline = []  # no simulated world (a real robot): plot the path alone
        from modules.controller.plot import plot_contour

        plot_contour(path, outline, self.path, self.records, title=self.results["reason"])

    def status(self) -> dict[str, Any]:
        return {
            "experiment": self.config.experiment,
            "started": self.started,
            "finished": self.finished,
            "steps": len(self.records),
            "taps": len(self.path),
        }


def _path_length(points: list[tuple[float, float]]) -> float:
    return sum(math.dist(a, b) for a, b in itertools.pairwise(points))
