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
object when the world can describe it. Stopped before the end (Ctrl-C, the launcher stopping), it writes
the results it has with ``completed: false`` and why. Started by ``tmw launch``, ``results.json`` also
records the launch (``application``: file, sha256 and text of the application file, the ``--set``
overrides; ``parameters``: the parameters after them), from the launcher's description that the runtime
hands every module (``Module.application``). A tap source that runs out (a replayed recording) ends the
run after the next stall with ``completed: false`` and ``reason: recording exhausted after N taps``, exit
code 0.

Crashes: the controller checkpoints the experiment after every step (:meth:`Module.save_state`); a
restarted controller goes on from the last recorded step instead of starting over. A decision it missed
while it was gone is still waiting in action generation (``pending``); it takes it from there, with the
pose from motor command and the truth from the world. It watches its peers (the modules its inputs and
clients are connected to, by the application): a peer that comes back after a
crash with the robot idle and nothing moving for ``RESTART_QUIET_S`` gets the stall recovery at once rather
than after ``stall_s``. ``results.json`` records every restart (``restarts``, ``outages``) and any step
missing from the trace (``gaps``).
"""

from __future__ import annotations

import contextlib
import itertools
import json
import logging
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field

from modules.messages import Decision, MotorState, MoveCommand, StepControl, Tap, WorldState
from perception.policies import circular_error_deg
from tactile_mw.discovery import NodeWatcher
from tactile_mw.errors import ConfigError, RpcError
from tactile_mw.files import write_atomically
from tactile_mw.join import Found, Join
from tactile_mw.module import Client, Command, CommandReply, Input, Module, ModuleConfig, Output
from tactile_mw.names import port_module
from tactile_mw.node import Node
from tactile_mw.ports import COMMAND, Fifo

log = logging.getLogger("modules.controller")

TRUTH_WAIT_S = 2.0
#: A peer back after a crash, and nothing moving for this long: a message was lost with it; recover now.
RESTART_QUIET_S = 0.5
#: A tap with no decision yet may still be on its way this long: tactile sensor holds a tap whose pose was
#: lost (with motor command) for its ``pose_wait_s``, 1 s by default, before it passes it on.
TAP_IN_FLIGHT_S = 1.5
#: The inputs a tap passes through on its way here: one made while their modules were gone went with them.
TAP_PIPELINE = ("taps", "decisions")
UNDECIDED_TAPS_KEPT = 64
PEER_STATUS_TIMEOUT_S = 1.0
#: Short: a peer that hangs must not hold the controller (a Ctrl-C must still find it free to write results).
RESUME_TIMEOUT_S = 1.0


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

    #: Its peers under their default names; an application connects them (``null``: not in it). The modules
    #: connected are the peers that must be alive before the experiment starts, and that it watches.
    default_connections = {
        "decisions": "active_perception/decision",
        "world": "sim_world/state",
        "motor": "motor_command/state",
        "taps": "tactile_sensor/taps",
        "action_rpc": "action_generation/rpc",
        "world_rpc": "sim_world/rpc",
        "motor_rpc": "motor_command/rpc",
        "sensor_rpc": "tactile_sensor/rpc",
    }
    decisions = Input(Decision, buffering=Fifo(256), handler="on_decision")
    world = Input(WorldState, buffering=Fifo(1024), handler="on_world")
    motor = Input(MotorState, buffering=Fifo(1024), handler="on_motor")
    taps = Input(Tap, buffering=Fifo(1024), handler="on_tap")
    action_rpc = Client(Command, CommandReply, timeout=5.0)
    world_rpc = Client(Command, CommandReply, timeout=5.0)
    motor_rpc = Client(Command, CommandReply, timeout=2.0)
    sensor_rpc = Client(Command, CommandReply, timeout=2.0)
    control = Output(StepControl, "control", qos=COMMAND)
    #: Motor commands of a data collection; in an exploration action generation owns them (the application
    #: connects motor command's ``commands`` to one of the two).
    moves = Output(MoveCommand, "moves", qos=COMMAND)

    @classmethod
    def check_connections(cls, config: ModuleConfig, where: str = "") -> None:
        super().check_connections(config, where)
        # Ground truth comes from the world's state: without it every decision would wait for a truth that
        # never comes (TRUTH_WAIT_S each) and the results would have no errors to report.
        truth = isinstance(config, ControllerConfig) and config.ground_truth
        if truth and cls.connection_of(config, cls.world) is None:
            raise ConfigError(
                f"{where or cls.default_name}.config.ground_truth: true, but inputs.world is not connected; "
                "connect it to the world's state (sim_world/state) or set ground_truth: false "
                "(no simulated world, as on hardware or in a replay)"
            )

    def on_start(self) -> None:
        self.started = False
        self.finished = False
        self.began_at = time.monotonic()
        self.path: list[tuple[float, float]] = []
        self.records: list[StepRecord] = []
        # A decision waits for its tap's pose (motor command) and, with ground truth, the world's truth:
        # they travel other ways and may come later. Whatever did not arrive in time will not come.
        truth = ("truth",) if self.config.ground_truth else ()
        self.waiting: Join[Decision] = Join(
            needs=("pose", *truth),
            also=() if truth else ("truth",),
            key=lambda decision: decision.command_id,
            release=self._released,
            wait_s=TRUTH_WAIT_S,
            keep=1024,
        )
        connected = {attr: self.connection(attr) for attr in self.default_connections}
        self.peers = sorted({port_module(port) for port in connected.values() if port is not None})
        self.motor_peer = port_module(connected["motor"]) if connected["motor"] else None
        self.tap_pipeline = {port_module(p) for a in TAP_PIPELINE if (p := connected[a]) is not None}
        self.last_progress = time.monotonic()
        self.last_control: StepControl | None = None
        self.stalls = 0
        self.off_object_run = 0
        self.launch = self.application or {}
        self.collected: list[np.ndarray] = []
        self.collect_plan: list[tuple[int, int]] = []
        self.next_command = 1
        self.began_wall = time.time()
        self.robot_moving = False
        self.outages: list[dict[str, Any]] = []
        self.peer_restarts: dict[str, int] = {}
        self._peers_gone: dict[str, tuple[float, int]] = {}
        self._peers_seen: set[str] = set()
        self.quick_check_at: float | None = None
        self.back_at = 0.0
        self.returned: tuple[str, float] | None = None  # the peer back after a crash, and when it left
        self.outcome: tuple[bool, str, int] | None = None  # how the experiment ended: completed, reason, code
        self.undecided_taps: dict[int, float] = {}  # command id -> when its tap was seen
        saved = self.restored_state()
        if saved and self.config.experiment != "collect_dataset":
            self._restore(saved)
        elif self.restarts:
            log.warning("restarted with no saved experiment: it starts from the beginning")
            self.outages.append({"module": self.name, "restart": self.restarts, "resumed_after_steps": 0})
        # An in-memory node (tests) has no session: no peers to watch there.
        self.watcher = (
            NodeWatcher(self.node.session, self.node.namespace, self._peer_changed)
            if isinstance(self.node, Node)
            else None
        )

    def on_stop(self) -> None:
        if self.watcher is not None:
            self.watcher.close()
        if not self.finished:
            # Stopped from outside (Ctrl-C, the launcher): what is known so far, marked incomplete.
            reason = f"stopped before the end ({self.stop_reason or 'stop requested'})"
            self.finished = True
            self.results = self._results(False, reason)
            write_atomically(self.config.out / "results.json", json.dumps(self.results, indent=2).encode())
            log.warning("results of the %d steps so far written, incomplete: %s", len(self.records), reason)

    # -- surviving crashes ----------------------------------------------------------------------------
    def _checkpoint(self) -> None:
        self.save_state(
            {
                "experiment": self.config.experiment,
                "started": self.started,
                "began_wall": self.began_wall,
                "records": [asdict(r) for r in self.records],
                "path": [list(p) for p in self.path],
                "stalls": self.stalls,
                "off_object_run": self.off_object_run,
                "last_control": self.last_control.model_dump(mode="json") if self.last_control else None,
                "outages": self.outages,
                "peer_restarts": self.peer_restarts,
                "outcome": self.outcome,
            }
        )

    def _restore(self, saved: dict[str, Any]) -> None:
        self.started = bool(saved["started"])
        self.began_wall = float(saved["began_wall"])
        self.began_at = time.monotonic() - (time.time() - self.began_wall)
        self.records = [StepRecord(**r) for r in saved["records"]]
        self.path = [(float(x), float(y)) for x, y in saved["path"]]
        self.stalls = int(saved["stalls"])
        self.off_object_run = int(saved["off_object_run"])
        control = saved.get("last_control")
        self.last_control = StepControl.model_validate(control) if control else None
        self.outages = list(saved.get("outages", []))
        self.peer_restarts = dict(saved.get("peer_restarts", {}))
        self.outages.append(
            {"module": self.name, "restart": self.restarts, "resumed_after_steps": len(self.records)}
        )
        log.info("resuming the experiment after step %d (restart %d)", len(self.records), self.restarts)
        self._checkpoint()  # this restart is on record even if the next one comes before any step
        # What was missed while gone is looked for at once, and once more when things have settled.
        self.back_at = time.monotonic()
        self.quick_check_at = self.back_at + RESTART_QUIET_S
        outcome = saved.get("outcome")
        if outcome is not None:  # it had ended, and crashed on its way out: end it again, the same way
            self.call_soon(lambda: self.finish(bool(outcome[0]), str(outcome[1]), int(outcome[2])))
            return
        self.call_soon(self._catch_up)
        self.call_soon(self._repeat_last_control)

    def _repeat_last_control(self) -> None:
        if self.last_control is not None:
            self.control.publish(self.last_control.model_copy())

    def _peer_changed(self, node: str, alive: bool) -> None:
        # On Zenoh's thread: hand it to the module's.
        self.call_soon(lambda: self._on_peer(node, alive))

    def _on_peer(self, node: str, alive: bool) -> None:
        if node not in self.peers:
            return
        now = time.monotonic()
        if not alive:
            self._peers_gone[node] = (now, len(self.records))
            log.warning("%s is gone (after step %d)", node, len(self.records))
            return
        gone = self._peers_gone.pop(node, None)
        first_time = node not in self._peers_seen
        self._peers_seen.add(node)
        if gone is None:
            if not first_time:
                log.info("%s announced again", node)
            return
        self.peer_restarts[node] = self.peer_restarts.get(node, 0) + 1
        self.outages.append({"module": node, "gone_after_steps": gone[1], "down_s": round(now - gone[0], 3)})
        log.info("%s is back after %.2f s", node, now - gone[0])
        self._checkpoint()
        if node == self.motor_peer:
            self.robot_moving = False  # its motion in flight went with it
        if self.started and not self.finished:
            self.back_at = now
            self.returned = (node, gone[0])
            self.quick_check_at = now + RESTART_QUIET_S

    def _quick_check(self) -> None:
        self.quick_check_at = None
        returned, self.returned = self.returned, None
        if not self.started or self.finished or self.config.experiment == "collect_dataset":
            return
        if returned is None:  # this controller's own restart: only a missed decision can hold the run
            self._catch_up()
            return
        if self.last_progress >= self.back_at or self.robot_moving or self.waiting:
            return  # things move: nothing was lost, or the stall recovery sees to it
        peer, gone_at = returned
        now = time.monotonic()
        in_flight = [
            seen
            for seen in self.undecided_taps.values()
            if now - seen < TAP_IN_FLIGHT_S and not (peer in self.tap_pipeline and seen >= gone_at)
        ]
        if in_flight:
            # Recovering now would start a second chain of taps beside the one still on its way.
            self.returned = returned
            self.quick_check_at = max(in_flight) + TAP_IN_FLIGHT_S
            return
        self._recover(f"{peer} came back and nothing moved for {RESTART_QUIET_S:g} s")

    def _catch_up(self) -> None:
        """Take a decision missed while this controller was gone from action generation, which waits on it."""
        if not self.started or self.finished or self.config.experiment == "collect_dataset":
            return
        try:
            reply = self.action_rpc.call(Command(command="pending"), timeout=RESUME_TIMEOUT_S)
        except RpcError as exc:
            log.warning("cannot ask action generation for a missed decision: %s", exc)
            return
        if not reply.ok or not isinstance(reply.data, dict):
            return
        decision = Decision.model_validate(reply.data)
        if self._known_step(decision.step):
            if self.last_control is not None and self.last_control.step == decision.step:
                self._repeat_last_control()
            return
        log.info("taking the decision of step %d missed while restarting", decision.step)
        self._fetch_missed(decision.command_id)
        self.on_decision(decision)

    def _known_step(self, step: int) -> bool:
        return any(r.step == step for r in self.records) or any(d.step == step for d in self.waiting)

    def _fetch_missed(self, command_id: int) -> None:
        """The pose and the truth of a tap whose messages went past while this controller was gone."""
        if not self.waiting.has("pose", command_id):
            with contextlib.suppress(RpcError):
                reply = self.motor_rpc.call(Command(command="status"), timeout=2.0)
                status = reply.data if reply.ok and isinstance(reply.data, dict) else {}
                # The robot has not moved since: action generation waits for this step's word.
                if status.get("last_id") == command_id and not status.get("busy"):
                    pose = (float(status["x_mm"]), float(status["y_mm"]))
                    self.path.append(pose)
                    self.waiting.offer("pose", command_id, pose)
        if self.config.ground_truth and not self.waiting.has("truth", command_id):
            with contextlib.suppress(RpcError):
                reply = self.world_rpc.call(Command(command="truth", args=[str(command_id)]), timeout=2.0)
                if reply.ok and isinstance(reply.data, dict):
                    self.waiting.offer("truth", command_id, WorldState.model_validate(reply.data))

    def _peer_restart_counts(self) -> dict[str, int]:
        """Restarts per module: the controller's own, what it saw, and what each peer says of itself."""
        counts = dict(self.peer_restarts)
        counts[self.name] = self.restarts
        for peer in self.peers:
            # Every module serves /<name>/rpc: its status says how often it restarted.
            client = self.node.rpc_client(f"/{peer}/rpc", Command, CommandReply)  # type: ignore[union-attr]
            try:
                reply = client.call(Command(command="status"), timeout=PEER_STATUS_TIMEOUT_S)
            except RpcError:
                continue  # the node closes its clients at the end
            if reply.ok and isinstance(reply.data, dict) and isinstance(reply.data.get("restarts"), int):
                counts[peer] = max(counts.get(peer, 0), reply.data["restarts"])
        return counts

    # -- starting -----------------------------------------------------------------------------------
    def update(self) -> None:
        if self.quick_check_at is not None and time.monotonic() >= self.quick_check_at:
            self._quick_check()
        if self.started and not self.finished and self.config.stall_s:
            self._recover_from_stall()
        # A decision whose pose or truth did not come in time: scored with what is known.
        self.waiting.expire()
        if self.started or self.finished:
            return
        if not self._peers_alive():
            if time.monotonic() - self.began_at > self.config.start_timeout_s:
                self.finish(False, f"peers {', '.join(self.peers)} not all alive", exit_code=1)
            return
        self.started = True
        self.last_progress = time.monotonic()
        if self.config.experiment == "collect_dataset":
            self._start_collection()
            return
        self._checkpoint()
        reply = self.action_rpc.call(
            Command(command="start", args=[repr(self.config.start_x_mm), repr(self.config.start_y_mm)])
        )
        if not reply.ok:
            self.finish(False, f"action generation refused to start: {reply.text}", exit_code=1)

    def _recover_from_stall(self) -> None:
        """A message lost to a crash or a network outage must not stop the experiment for ever."""
        if time.monotonic() - self.last_progress < self.config.stall_s:
            return
        if self.config.experiment == "collect_dataset":
            self.last_progress = time.monotonic()
            self.stalls += 1
            log.warning("no tap for %.1f s: asking for this position's tap again", self.config.stall_s)
            self._collect_next()
            return
        exhausted = self._taps_exhausted()
        if exhausted is not None:
            self.finish(False, exhausted)
            return
        self._recover(f"no progress for {self.config.stall_s:g} s")

    def _taps_exhausted(self) -> str | None:
        """Why no tap can come any more (a replayed recording has run out), or ``None``."""
        if self.connection("sensor_rpc") is None:
            return None
        try:
            reply = self.sensor_rpc.call(Command(command="status"), timeout=PEER_STATUS_TIMEOUT_S)
        except RpcError:
            return None  # the sensor may be restarting: the stall recovery goes on
        backend = reply.data.get("backend") if reply.ok and isinstance(reply.data, dict) else None
        if isinstance(backend, dict) and backend.get("exhausted") is True:
            return f"recording exhausted after {backend.get('recorded_taps')} taps"
        return None

    def _recover(self, why: str) -> None:
        self.last_progress = time.monotonic()
        self.stalls += 1
        log.warning("%s: re-sending the last step control and asking for a tap", why)
        self._catch_up()
        if self.finished:
            return
        self._repeat_last_control()
        try:
            reply = self.action_rpc.call(Command(command="resume"), timeout=RESUME_TIMEOUT_S)
        except RpcError:
            return  # action generation may be restarting; the next stall tries again
        if reply.ok and reply.data == "inactive" and not self.finished:
            if self.records:
                self.finish(False, "action generation stopped exploring before the end", exit_code=1)
                return
            log.warning("action generation has not started the exploration: starting it again")
            with contextlib.suppress(RpcError):  # the next stall tries again
                self.action_rpc.call(
                    Command(
                        command="start", args=[repr(self.config.start_x_mm), repr(self.config.start_y_mm)]
                    )
                )

    def _peers_alive(self) -> bool:
        from tactile_mw.discovery import list_alive

        node = self.node
        if node is None:
            return False
        if not self.peers or not isinstance(node, Node):  # in memory (tests): the peers are on the bus
            return True
        alive = list_alive(node.session, node.namespace, timeout=1.0)
        return all(peer in alive for peer in self.peers)

    # -- what the world and the robot say -------------------------------------------------------------
    def on_world(self, state: WorldState) -> None:
        self.last_progress = time.monotonic()
        self._tap_seen(state.command_id)
        self.waiting.offer("truth", state.command_id, state)

    def _tap_seen(self, command_id: int) -> None:
        self.undecided_taps.setdefault(command_id, self.last_progress)
        while len(self.undecided_taps) > UNDECIDED_TAPS_KEPT:
            del self.undecided_taps[next(iter(self.undecided_taps))]

    def on_motor(self, state: MotorState) -> None:
        self.last_progress = time.monotonic()
        self.robot_moving = state.status == "moving"
        if state.status == "tapped":
            self._tap_seen(state.command_id)
            self.path.append((state.x_mm, state.y_mm))
            self.waiting.offer("pose", state.command_id, (state.x_mm, state.y_mm))
        elif state.status in ("refused", "stopped", "withdrawn") and self.started and not self.finished:
            self.finish(False, f"motor command {state.status} command {state.command_id}: {state.detail}")

    # -- contour following and edge detection ---------------------------------------------------------
    def on_decision(self, decision: Decision) -> None:
        self.last_progress = time.monotonic()
        for command_id in [c for c in self.undecided_taps if c <= decision.command_id]:
            del self.undecided_taps[command_id]
        if self.finished or decision.kind != "decided":
            return
        if self._known_step(decision.step):
            return  # taken already from action generation after a restart
        # The robot's pose for this tap, and the world's truth, travel other ways and may come later.
        self.waiting.add(decision)

    def _released(self, decision: Decision, found: Found) -> None:
        if not self.finished:
            self._decided(decision, found)

    def _decided(self, decision: Decision, found: Found) -> None:
        x, y = found.get(
            "pose", self.path[-1] if self.path else (self.config.start_x_mm, self.config.start_y_mm)
        )
        record = StepRecord(
            step=decision.step,
            taps=decision.taps,
            x_mm=x,
            y_mm=y,
            perceived_angle_deg=decision.angle_deg,
            perceived_position_mm=decision.position_mm,
        )
        truth = found.get("truth")
        if truth is not None:
            record.true_angle_deg = truth.true_angle_deg
            record.true_position_mm = truth.true_offset_mm
            record.on_object = truth.on_object
            record.angle_error_deg = float(circular_error_deg(decision.angle_deg, truth.true_angle_deg))
            record.position_error_mm = abs(decision.position_mm - truth.true_offset_mm)
        self.records.append(record)
        reason = self._end_reason(record)
        self.last_control = StepControl(step=decision.step, proceed=reason is None, reason=reason or "")
        # Saved before the word goes out: a restarted controller repeats it, never decides the step again.
        self._checkpoint()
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
            reply = self.world_rpc.call(Command(command="set_edge", args=[repr(angle)]))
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
        self.outcome = (completed, reason, exit_code)
        if self.config.experiment != "collect_dataset":
            self._checkpoint()
        with contextlib.suppress(RpcError):  # action generation may be gone already; the run is over anyway
            self.action_rpc.call(Command(command="halt"))
        self.results = self._results(completed, reason, self._peer_restart_counts())
        out = self.config.out
        write_atomically(out / "results.json", json.dumps(self.results, indent=2).encode())
        if self.config.plot and self.config.experiment != "collect_dataset":
            self._plot(out / "contour.png")
        self.request_stop(reason, exit_code=exit_code)

    def _results(
        self, completed: bool, reason: str, restarts: dict[str, int] | None = None
    ) -> dict[str, Any]:
        steps = sorted(r.step for r in self.records)
        gaps = sorted(set(range(steps[0], steps[-1] + 1)) - set(steps)) if steps else []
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
            # A data collection records no perception steps: its taps are the ones it collected.
            "total_taps": sum(r.taps for r in self.records) + len(self.collected),
            "path": [list(p) for p in self.path],
            "duration_s": round(time.time() - self.began_wall, 3),
            "stalls_recovered": self.stalls,
            "restarts": restarts
            if restarts is not None
            else {**self.peer_restarts, self.name: self.restarts},
            "outages": self.outages,
            "gaps": gaps,
            # The application and parameters (after --set) of the launch that made these results.
            "application": self.launch.get("application"),
            "parameters": self.launch.get("parameters"),
        }

    def _plot(self, path: Path) -> None:
        outline: list[list[float]] = []
        try:
            reply = self.world_rpc.call(Command(command="outline"))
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
