"""Robot backend ``grbl``: a Cartesian table run by GRBL 1.1 firmware over a serial port.

GRBL (the Arduino CNC controller of most hobby XY tables) speaks lines of G-code, each answered ``ok`` or
``error:N``; asynchronous ``ALARM:N`` lines and ``<State|MPos:x,y,z|...>`` status reports; and single-byte
real-time commands that bypass its input buffer (``?`` status, ``!`` feed hold, ``~`` resume, 0x18 soft
reset). This backend:

- waits for the ``Grbl 1.1x ['$' for help]`` banner at start (soft-resetting once if the board did not
  reset on opening), then homes (``$H``) or unlocks (``$X``) as configured;
- streams a move's lines with character counting, so never more unacknowledged bytes are in flight than
  GRBL's 128-byte receive buffer holds;
- knows a move is complete when every line is acknowledged and a status report says ``Idle``; the last line
  is ``G4 P0``, whose ``ok`` GRBL sends only once the motions before it are done;
- refuses a target outside the work area before sending anything;
- stops with feed hold then soft reset (position kept, no alarm), and for a reflex lifts the fingertip;
- after any fault (alarm, lost acknowledgement, a controller that stops answering, a port that disappears
  and comes back) re-reads the machine position from a status report and reports that true pose; a move
  is never sent twice.

Positions: the application's (x, y) is the machine position (``MPos``) minus ``origin``. Every motion is
``G53`` (machine coordinates), so work offsets set on the controller change nothing.
"""

from __future__ import annotations

import logging
import math
import re
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import serial
from pydantic import Field, model_validator

from modules.backends import BackendParams, MoveDone, ThreadedRobot
from modules.messages import MoveCommand
from modules.serial_link import open_port, reopen_port
from tactile_mw.errors import ModuleError
from tactile_mw.node import NodeProtocol
from tactile_mw.rpc import Executor

log = logging.getLogger("modules.motor_command.grbl")

#: GRBL 1.1 ``error:N`` codes (from the GRBL wiki's error code table), shortened.
GRBL_ERRORS: dict[int, str] = {
    1: "G-code words consist of a letter and a value; letter was not found",
    2: "numeric value format is not valid or missing an expected value",
    3: "'$' system command was not recognized or supported",
    4: "negative value received for an expected positive value",
    5: "homing cycle is not enabled via settings ($22)",
    6: "minimum step pulse time must be greater than 3 us",
    7: "EEPROM read failed; reset and restored to default values",
    8: "'$' command cannot be used unless GRBL is idle",
    9: "G-code locked out during alarm or jog state",
    10: "soft limits cannot be enabled without homing also enabled",
    11: "max characters per line exceeded; line was not processed",
    12: "'$' setting value exceeds the maximum step rate supported",
    13: "safety door detected as opened and door state initiated",
    14: "build info or startup line exceeded EEPROM line length limit",
    15: "jog target exceeds machine travel; command ignored",
    16: "jog command with no '=' or contains prohibited g-code",
    17: "laser mode requires PWM output",
    20: "unsupported or invalid g-code command found in block",
    21: "more than one g-code command from same modal group found in block",
    22: "feed rate has not yet been set or is undefined",
    23: "G-code command in block requires an integer value",
    24: "two G-code commands that both require the XYZ axis words were detected in the block",
    25: "a G-code word was repeated in the block",
    26: "a G-code command requires XYZ axis words in the block, but none were detected",
    27: "N line number value is not within the valid range of 1 - 9,999,999",
    28: "a G-code command is missing some required P or L value words",
    29: "GRBL supports six work coordinate systems G54-G59 only",
    30: "G53 requires either a G0 seek or G1 feed motion mode to be active",
    31: "there are unused axis words in the block and G80 motion mode cancel is active",
    32: "a G2 or G3 arc has no XYZ axis words in the selected plane",
    33: "the motion command has an invalid target",
    34: "a G2 or G3 arc, traced with the radius definition, had a mathematical error",
    35: "a G2 or G3 arc, traced with the offset definition, is missing the IJK offset word",
    36: "there are unused, leftover G-code words that aren't used by any command in the block",
    37: "G43.1 dynamic tool length offset cannot apply an offset to an axis other than its configured axis",
    38: "tool number greater than max supported value",
}

#: GRBL 1.1 ``ALARM:N`` codes, with whether the machine position survives the alarm.
GRBL_ALARMS: dict[int, str] = {
    1: "hard limit triggered; machine position is likely lost, re-homing is highly recommended",
    2: "G-code motion target exceeds machine travel; machine position safely retained",
    3: "reset while in motion; position may be lost, re-homing is highly recommended",
    4: "probe fail: the probe is not in the expected initial state",
    5: "probe fail: the probe did not contact the workpiece",
    6: "homing fail: reset during active homing cycle",
    7: "homing fail: safety door was opened during active homing cycle",
    8: "homing fail: cycle failed to clear limit switch when pulling off",
    9: "homing fail: could not find limit switch within search distance",
    10: "homing fail: could not find the second limit switch for self-squaring",
}

REALTIME_STATUS = b"?"
REALTIME_HOLD = b"!"
REALTIME_RESUME = b"~"
REALTIME_RESET = b"\x18"

_BANNER = re.compile(r"^Grbl (\d+\.\d+\w*)")
_STATUS = re.compile(r"^<([A-Za-z]+)(?::(\d))?\|(.*)>$")
_POSITION_TOLERANCE_MM = 0.01


def describe_error(code: int) -> str:
    return f"error:{code} ({GRBL_ERRORS.get(code, 'unknown error code')})"


def describe_alarm(code: int) -> str:
    return f"ALARM:{code} ({GRBL_ALARMS.get(code, 'unknown alarm code')})"


@dataclass(frozen=True)
class Status:
    """One ``<...>`` status report: the machine state and its position in machine coordinates."""

    state: str  # Idle, Run, Hold, Jog, Alarm, Door, Check, Home, Sleep
    substate: int | None
    x: float
    y: float
    z: float

    @property
    def idle(self) -> bool:
        return self.state == "Idle"

    @property
    def held(self) -> bool:
        """A feed hold that has come to a stop (``Hold:0``)."""
        return self.state == "Hold" and self.substate == 0


def parse_status(line: str, wco: tuple[float, float, float] | None) -> tuple[Status | None, Any]:
    """A status report into :class:`Status` and the work coordinate offset it carried (or ``wco``).

    Reports carry ``MPos`` (``$10=1``, GRBL's default) or ``WPos`` plus, every few reports, ``WCO``;
    ``MPos = WPos + WCO``. Returns ``(None, wco)`` for a report whose position cannot be known yet.
    """
    match = _STATUS.match(line)
    if match is None:
        return None, wco
    state, sub, body = match.group(1), match.group(2), match.group(3)
    fields = dict(part.split(":", 1) for part in body.split("|") if ":" in part)
    try:
        if "WCO" in fields:
            a, b, c = (float(v) for v in fields["WCO"].split(",")[:3])
            wco = (a, b, c)
        if "MPos" in fields:
            x, y, z = (float(v) for v in fields["MPos"].split(",")[:3])
        elif "WPos" in fields and wco is not None:
            wx, wy, wz = (float(v) for v in fields["WPos"].split(",")[:3])
            x, y, z = wx + wco[0], wy + wco[1], wz + wco[2]
        else:
            return None, wco
    except ValueError:
        return None, wco
    return Status(state, int(sub) if sub is not None else None, x, y, z), wco


class GrblFault(ModuleError):
    """The link or the controller failed during a motion; the message says what happened."""


class GrblParams(BackendParams):
    port: str = Field(default="/dev/ttyUSB0", description="the controller's serial device (or udev name)")
    baud: int = Field(default=115200, gt=0, description="GRBL 1.1 runs at 115200 baud")
    homing: Literal["home", "unlock", "none"] = Field(
        default="home",
        description="at start: home ($H), unlock an alarm without homing ($X), or neither",
    )
    origin_x_mm: float = Field(default=0.0, description="machine x of the application's x = 0")
    origin_y_mm: float = Field(default=0.0, description="machine y of the application's y = 0")
    x_min_mm: float = Field(default=0.0, description="work area, machine coordinates")
    x_max_mm: float = 300.0
    y_min_mm: float = 0.0
    y_max_mm: float = 300.0
    z_min_mm: float = Field(default=-100.0, description="lowest machine z a tap may press to")
    z_max_mm: float = 0.0
    feed_xy_mm_min: float = Field(default=3000.0, gt=0, description="XY travel feed rate")
    feed_z_mm_min: float = Field(default=600.0, gt=0, description="z feed rate of the tap")
    z_surface_mm: float = Field(default=-10.0, description="machine z where the pad touches the object")
    tap_depth_mm: float = Field(default=2.5, gt=0, description="how far a tap presses below the surface")
    lift_mm: float = Field(default=3.0, gt=0, description="travel height above the surface")
    tap_dwell_s: float = Field(default=1.6, ge=0, description="hold at full depth (a 2 s tap at 50 Hz)")
    rx_buffer_bytes: int = Field(default=128, ge=16, description="GRBL's serial receive buffer")
    boot_wait_s: float = Field(
        default=2.5, gt=0, description="time for the banner after opening (Arduino reset)"
    )
    banner_timeout_s: float = Field(default=3.0, gt=0, description="time for the banner after a soft reset")
    homing_timeout_s: float = Field(default=60.0, gt=0)
    ack_timeout_s: float = Field(
        default=2.0, gt=0, description="an idle controller that owes an ok this long lost it"
    )
    status_timeout_s: float = Field(
        default=1.0, gt=0, description="a status request unanswered this long: the controller is stuck"
    )
    recover_timeout_s: float = Field(
        default=10.0, gt=0, description="how long to wait for a stuck or unplugged controller to come back"
    )
    move_margin_s: float = Field(default=5.0, gt=0, description="a move may take this much over its estimate")
    poll_interval_s: float = Field(default=0.05, gt=0, description="status requests while moving")

    @model_validator(mode="after")
    def _consistent(self) -> GrblParams:
        if self.x_min_mm >= self.x_max_mm or self.y_min_mm >= self.y_max_mm or self.z_min_mm >= self.z_max_mm:
            raise ValueError("work area minimums must be below maximums")
        if not self.z_min_mm <= self.z_press_mm < self.z_travel_mm <= self.z_max_mm:
            raise ValueError(
                f"the tap (z {self.z_press_mm:g} to {self.z_travel_mm:g} mm) must lie within "
                f"z_min_mm..z_max_mm ({self.z_min_mm:g}..{self.z_max_mm:g})"
            )
        return self

    @property
    def z_travel_mm(self) -> float:
        return self.z_surface_mm + self.lift_mm

    @property
    def z_press_mm(self) -> float:
        return self.z_surface_mm - self.tap_depth_mm


class GrblLink:
    """The serial conversation with GRBL: a reader thread, character counting, status requests.

    Every method may be called from any thread. Lines GRBL sends are dispatched by the reader: ``ok`` and
    ``error:N`` acknowledge the oldest line in flight; ``ALARM:N`` and the banner (a reset) empty GRBL's
    buffer, so nothing is in flight after them; status reports wake whoever asked.
    """

    def __init__(self, params: GrblParams) -> None:
        self.params = params
        self._serial: serial.Serial | None = None
        self._write_lock = threading.Lock()
        self._cond = threading.Condition()
        self._in_flight: deque[tuple[int, str]] = deque()  # (bytes, line), oldest first
        self._status: Status | None = None
        self._status_seq = 0
        self._wco: Any = None
        self.banners = 0
        self.version = ""
        self.alarm: int | None = None
        self.errors: list[tuple[str, int]] = []
        self.messages: deque[str] = deque(maxlen=32)
        self.lost: str = ""  # why the port is gone; empty while connected
        self.acks = 0
        self.unexpected_acks = 0
        self._gc_seq = 0
        self._reader: threading.Thread | None = None
        self._closing = False

    # -- connection ---------------------------------------------------------------------------------
    def connect(self, deadline: float | None = None) -> None:
        """Open the port (retrying until ``deadline`` if given) and start reading it."""
        p = self.params
        if deadline is None:
            link = open_port(p.port, p.baud, read_timeout_s=0.05)
        else:
            link = reopen_port(p.port, p.baud, 0.05, deadline, poll_s=min(0.2, p.poll_interval_s * 4))
        with self._cond:
            self._serial = link
            self.lost = ""
            self._in_flight.clear()
            self._status = None
        self._reader = threading.Thread(target=self._read_loop, args=(link,), name="grbl-reader", daemon=True)
        self._reader.start()

    def close(self) -> None:
        self._closing = True
        link = self._serial
        if link is not None:
            link.close()  # the reader's next read fails and it ends
        if self._reader is not None and self._reader is not threading.current_thread():
            self._reader.join(timeout=2.0)
        self._closing = False

    # -- reading ------------------------------------------------------------------------------------
    def _read_loop(self, link: serial.Serial) -> None:
        buffer = b""
        while True:
            try:
                chunk = link.read(link.in_waiting or 1)
            except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
                # TypeError/AttributeError: pyserial's read on a port closed under it by close().
                with self._cond:
                    if not self._closing:
                        self.lost = f"the serial port {self.params.port} failed: {exc}"
                        log.warning("grbl: %s", self.lost)
                    else:
                        self.lost = "closed"
                    self._cond.notify_all()
                return
            if not chunk:
                continue
            buffer += chunk
            *lines, buffer = re.split(rb"\r?\n|\r", buffer)
            for raw in lines:
                if raw:
                    self._dispatch(raw.decode("ascii", errors="replace").strip())

    def _dispatch(self, line: str) -> None:
        with self._cond:
            if line == "ok" or line.startswith("error:"):
                self._on_ack(line)
            elif line.startswith("<"):
                self._on_status(line)
            elif line.startswith("ALARM:"):
                self._on_alarm(line)
            elif (banner := _BANNER.match(line)) is not None:
                self.version = banner.group(1)
                self.banners += 1
                self._in_flight.clear()  # a reset empties GRBL's receive buffer and planner
            elif line.startswith("[GC:"):
                self._gc_seq += 1
                self._in_flight.clear()
                self._in_flight.append((3, "$G"))  # [GC:...] comes before $G's own ok
            elif line.startswith("["):
                self.messages.append(line)
                if "Unlocked" in line:
                    self.alarm = None
            else:
                self.messages.append(line)
                log.debug("grbl: unexpected line %r", line)
            self._cond.notify_all()

    def _on_ack(self, line: str) -> None:
        """``ok`` or ``error:N``: the oldest line in flight is done (called holding ``_cond``)."""
        if self._in_flight:
            _, sent = self._in_flight.popleft()
        else:
            sent = ""
            self.unexpected_acks += 1
        if line != "ok":
            try:
                code = int(line.split(":", 1)[1])
            except ValueError:
                code = 0
            self.errors.append((sent, code))
            log.warning("grbl: %r answered %s", sent, describe_error(code))
        self.acks += 1

    def _on_status(self, line: str) -> None:
        """A ``<...>`` status report (called holding ``_cond``)."""
        status, self._wco = parse_status(line, self._wco)
        if status is not None:
            self._status = status
            self._status_seq += 1
            if status.state == "Alarm" and self.alarm is None:
                self.alarm = 0  # locked (e.g. homing required) without an ALARM line seen

    def _on_alarm(self, line: str) -> None:
        """``ALARM:N`` (called holding ``_cond``)."""
        try:
            self.alarm = int(line.split(":", 1)[1])
        except ValueError:
            self.alarm = 0
        self._in_flight.clear()  # an alarm resets GRBL: what was buffered is gone
        log.warning("grbl: %s", describe_alarm(self.alarm))

    # -- writing ------------------------------------------------------------------------------------
    def realtime(self, command: bytes) -> None:
        """A real-time command: one byte GRBL acts on at once, outside its receive buffer."""
        self._write(command)

    def _write(self, data: bytes) -> None:
        link = self._serial
        if link is None or self.lost:
            raise GrblFault(self.lost or "the serial port is not open")
        with self._write_lock:
            try:
                link.write(data)
            except (serial.SerialException, OSError) as exc:
                with self._cond:
                    self.lost = f"the serial port {self.params.port} failed: {exc}"
                    self._cond.notify_all()
                raise GrblFault(self.lost) from None

    @property
    def in_flight_bytes(self) -> int:
        with self._cond:
            return sum(n for n, _ in self._in_flight)

    @property
    def in_flight(self) -> int:
        with self._cond:
            return len(self._in_flight)

    def send_line(self, line: str, deadline: float, abort: Callable[[], str]) -> None:
        """Send one line once GRBL's receive buffer has room for it (character counting).

        ``abort`` returns a non-empty reason to give up waiting. Raises :class:`GrblFault`.
        """
        data = (line + "\n").encode("ascii")
        room = self.params.rx_buffer_bytes - 1  # GRBL's ring buffer keeps one slot free
        if len(data) > room:
            raise GrblFault(f"line {line!r} is longer than GRBL's receive buffer")
        with self._cond:
            while sum(n for n, _ in self._in_flight) + len(data) > room:
                self._check(abort)
                if time.monotonic() > deadline:
                    raise GrblFault("GRBL stopped acknowledging lines (its receive buffer never emptied)")
                self._cond.wait(timeout=0.05)
            self._check(abort)
            self._in_flight.append((len(data), line))
        self._write(data)

    def _check(self, abort: Callable[[], str]) -> None:
        reason = abort()
        if reason:
            raise GrblFault(reason)
        if self.lost:
            raise GrblFault(self.lost)
        if self.alarm:
            raise GrblFault(f"GRBL raised {describe_alarm(self.alarm)}")

    def wait_acknowledged(self, deadline: float, abort: Callable[[], str]) -> None:
        with self._cond:
            while self._in_flight:
                self._check(abort)
                if time.monotonic() > deadline:
                    raise GrblFault("GRBL did not acknowledge every line in time")
                self._cond.wait(timeout=0.05)

    def _wait_for(self, done: Callable[[], bool], timeout: float) -> bool:
        """Wait until ``done()`` (checked under the lock, after every line GRBL sends) or the port is lost."""
        end = time.monotonic() + timeout
        with self._cond:
            while not done() and not self.lost:
                left = end - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(timeout=left)
            return done()

    def request_status(self, timeout: float) -> Status | None:
        """Ask ``?`` and wait for the report; None if none came within ``timeout``."""
        with self._cond:
            seq = self._status_seq
        self._write(REALTIME_STATUS)
        if not self._wait_for(lambda: self._status_seq != seq, timeout):
            return None
        with self._cond:
            return self._status

    def wait_banner(self, after: int, timeout: float) -> bool:
        """Wait for a banner later than the ``after``-th; True if one came."""
        return self._wait_for(lambda: self.banners > after, timeout)

    def synchronise(self, timeout: float) -> bool:
        """``$G`` and wait for its ``[GC:...]``: every line sent before it has been processed by then.

        Recovers the count after a lost ``ok``: what is in flight is reset to ``$G`` alone.
        """
        with self._cond:
            seq = self._gc_seq
            self._in_flight.clear()
        self._write(b"$G\n")
        return self._wait_for(lambda: self._gc_seq != seq, timeout)

    def garbage_seen(self) -> str:
        with self._cond:
            return " ".join(self.messages)[-60:]


class GrblRobot(ThreadedRobot):
    """The XY table and z axis of the rig, on GRBL 1.1. See the module docstring for the protocol."""

    thread_name = "grbl-move"
    Params = GrblParams
    params: GrblParams

    def __init__(self, params: GrblParams) -> None:
        super().__init__(params)
        self.link = GrblLink(params)
        self._abort: str = ""  # "", "withdraw" or "stop"
        self.alarm_detail = ""
        self.machine = (0.0, 0.0, 0.0)
        self.counts = {
            "moves": 0,
            "refused": 0,
            "faults": 0,
            "alarms": 0,
            "lost_acks": 0,
            "reconnects": 0,
            "holds": 0,
            "resets": 0,
        }

    # -- lifecycle ----------------------------------------------------------------------------------
    def open(self, node: NodeProtocol, call_soon: Executor) -> None:
        try:
            before = self.link.banners
            self.link.connect()
            self._handshake(banners_before=before)
        except ModuleError:
            self.link.close()
            raise

    def close(self) -> None:
        if self.busy:
            self.stop()
            if self._worker is not None:
                self._worker.join(timeout=self.params.recover_timeout_s + 2)
        self.link.close()

    def status(self) -> dict[str, Any]:
        return {
            "grbl": self.link.version,
            "machine_mm": list(self.machine),
            "alarm": self.alarm_detail,
            **self.counts,
        }

    def _handshake(self, banners_before: int) -> None:
        """Banner, homing or unlock, modes; leaves the fingertip at travel height and the pose known."""
        p = self.params
        if not self.link.wait_banner(banners_before, p.boot_wait_s):
            # No reset on opening (no DTR auto-reset, or already past it): ask for one.
            seen = self.link.banners
            self.link.realtime(REALTIME_RESET)
            if not self.link.wait_banner(seen, p.banner_timeout_s):
                if self.link.lost:
                    raise ModuleError(f"{p.port}: {self.link.lost}")
                heard = self.link.garbage_seen()
                raise ModuleError(
                    f"{p.port}: no GRBL banner at {p.baud} baud within "
                    f"{p.boot_wait_s + p.banner_timeout_s:g} s"
                    + (f" (heard {heard!r})" if heard else " (heard nothing)")
                    + "; check params.baud (GRBL 1.1 runs at 115200) and that this is the GRBL controller"
                )
        self.link.messages.clear()
        status = self._status_or_fail("after its banner")
        alarmed = status.state == "Alarm" or self.link.alarm is not None
        if p.homing == "home":
            self._run_system("$H", p.homing_timeout_s, "homing ($H)")
        elif alarmed and p.homing == "unlock":
            self._run_system("$X", p.banner_timeout_s, "unlock ($X)")
        elif alarmed:
            raise ModuleError(
                f"{p.port}: GRBL is in alarm (homing required); set the backend's params.homing to "
                "home (or unlock, if the machine position is known to be right)"
            )
        self.link.alarm = None
        self.alarm_detail = ""
        deadline = self._lift_deadline()
        self._send_all(["G21 G90 G94", f"G53 G0 Z{p.z_travel_mm:.3f}", "G4 P0"], deadline)
        self._settle(deadline)

    def _run_system(self, command: str, timeout: float, what: str) -> None:
        try:
            self.link.send_line(command, time.monotonic() + timeout, abort=lambda: "")
            self.link.wait_acknowledged(time.monotonic() + timeout, abort=lambda: "")
        except GrblFault as exc:
            raise ModuleError(f"{self.params.port}: {what} failed: {exc}") from None
        failed = [code for sent, code in self.link.errors if sent == command]
        self.link.errors.clear()
        if failed:
            hint = "; set the backend's params.homing to unlock or none" if command == "$H" else ""
            raise ModuleError(f"{self.params.port}: {what} failed with {describe_error(failed[-1])}{hint}")
        self.link.alarm = None

    def _status_or_fail(self, when: str) -> Status:
        status = self.link.request_status(self.params.status_timeout_s)
        if status is None:
            raise ModuleError(f"{self.params.port}: GRBL sent no status report {when}")
        self._note(status)
        return status

    def _note(self, status: Status) -> None:
        self.machine = (status.x, status.y, status.z)

    def _pose(self) -> tuple[float, float]:
        return self.machine[0] - self.params.origin_x_mm, self.machine[1] - self.params.origin_y_mm

    # -- motions ------------------------------------------------------------------------------------
    def _arm(self) -> None:
        self._abort = ""

    def _lines(self, mx: float, my: float, tap: bool) -> list[str]:
        p = self.params
        lines = [
            f"G53 G1 Z{p.z_travel_mm:.3f} F{p.feed_z_mm_min:.0f}",
            f"G53 G1 X{mx:.3f} Y{my:.3f} F{p.feed_xy_mm_min:.0f}",
        ]
        if tap:
            lines += [
                f"G53 G1 Z{p.z_press_mm:.3f} F{p.feed_z_mm_min:.0f}",
                f"G4 P{p.tap_dwell_s:.3f}",
                f"G53 G1 Z{p.z_travel_mm:.3f} F{p.feed_z_mm_min:.0f}",
            ]
        return [*lines, "G4 P0"]  # its ok comes once every motion before it is done

    def _estimate_s(self, mx: float, my: float, tap: bool) -> float:
        p = self.params
        travel = math.dist(self.machine[:2], (mx, my)) / (p.feed_xy_mm_min / 60)
        lift = abs(self.machine[2] - p.z_travel_mm) / (p.feed_z_mm_min / 60)
        press = 2 * (p.z_travel_mm - p.z_press_mm) / (p.feed_z_mm_min / 60) + p.tap_dwell_s if tap else 0.0
        return travel + lift + press

    def _move(self, command: MoveCommand, x_mm: float, y_mm: float, done: MoveDone) -> None:
        p = self.params
        mx, my = x_mm + p.origin_x_mm, y_mm + p.origin_y_mm
        if not (p.x_min_mm <= mx <= p.x_max_mm and p.y_min_mm <= my <= p.y_max_mm):
            self.counts["refused"] += 1
            x, y = self._pose()
            done(
                x,
                y,
                False,
                f"machine target ({mx:.3f}, {my:.3f}) mm is outside the gantry's work area "
                f"(x {p.x_min_mm:g}..{p.x_max_mm:g}, y {p.y_min_mm:g}..{p.y_max_mm:g}); nothing was sent",
            )
            return
        if self.alarm_detail:
            x, y = self._pose()
            done(x, y, False, f"GRBL is in {self.alarm_detail}; fix the cause and restart motor_command")
            return
        try:
            if self.link.lost:
                self._reconnect()  # the port went while idle; nothing of this move was sent yet
            lines = self._lines(mx, my, command.tap)
            deadline = time.monotonic() + self._estimate_s(mx, my, command.tap) * 1.5 + p.move_margin_s
            self._send_all(lines, deadline)
            self._settle(deadline)
        except GrblFault as exc:
            done(*self._recover(str(exc)))
            return
        except ModuleError as exc:  # reconnect failed: nothing was sent
            x, y = self._pose()
            done(x, y, False, str(exc))
            return
        self.counts["moves"] += 1
        x, y = self._pose()
        if (
            abs(self.machine[0] - mx) > _POSITION_TOLERANCE_MM
            or abs(self.machine[1] - my) > _POSITION_TOLERANCE_MM
        ):
            done(
                x,
                y,
                False,
                f"GRBL stopped at ({x:.3f}, {y:.3f}) mm, not at the target; the move was not resent",
            )
            return
        done(x, y, command.tap, "")

    def _abort_reason(self) -> str:
        if self._abort == "withdraw":
            return "reflex: withdrawn"
        if self._abort == "stop":
            return "stopped"
        return ""

    def _send_all(self, lines: list[str], deadline: float) -> None:
        """Stream ``lines``; a status request every poll interval tells a lost ok from a busy controller."""
        abort = self._abort_reason
        errors_before = len(self.link.errors)
        for line in lines:
            self.link.send_line(line, deadline, abort)
        self._acknowledged(deadline)
        new_errors = self.link.errors[errors_before:]
        if new_errors:
            sent, code = new_errors[0]
            raise GrblFault(f"GRBL refused {sent!r}: {describe_error(code)}")

    def _acknowledged(self, deadline: float) -> None:
        """Wait until every line is acknowledged, watching the controller while it works."""
        p = self.params
        acks = self.link.acks
        progress_at = time.monotonic()
        while self.link.in_flight:
            try:
                self.link.wait_acknowledged(
                    min(deadline, time.monotonic() + p.poll_interval_s), self._abort_reason
                )
                return
            except GrblFault:
                if self._abort_reason() or self.link.lost or self.link.alarm:
                    raise
            status = self.link.request_status(p.status_timeout_s)
            if status is None:
                raise GrblFault(f"GRBL stopped answering status requests for {p.status_timeout_s:g} s")
            self._note(status)
            if time.monotonic() > deadline:
                raise GrblFault("the move took longer than its estimate plus move_margin_s")
            if self.link.acks != acks or not status.idle:
                acks, progress_at = self.link.acks, time.monotonic()
                continue
            # Idle, owing oks, and nothing acknowledged for a while (a dwell is idle too: allow for it).
            if time.monotonic() - progress_at > p.ack_timeout_s + p.tap_dwell_s:
                self._resynchronise()
                return

    def _resynchronise(self) -> None:
        p = self.params
        owed = self.link.in_flight
        if not self.link.synchronise(p.status_timeout_s + p.ack_timeout_s):
            raise GrblFault("GRBL owed acknowledgements and did not answer $G")
        self.counts["lost_acks"] += owed
        log.warning("grbl: %d acknowledgement(s) lost on the line; counts resynchronised with $G", owed)
        self.link.wait_acknowledged(time.monotonic() + p.ack_timeout_s, self._abort_reason)

    def _settle(self, deadline: float) -> None:
        """Every line acknowledged: wait for ``Idle`` and note the position."""
        while True:
            status = self.link.request_status(self.params.status_timeout_s)
            if status is None:
                raise GrblFault(
                    f"GRBL stopped answering status requests for {self.params.status_timeout_s:g} s"
                )
            self._note(status)
            if status.idle:
                return
            if status.state == "Alarm":
                raise GrblFault(f"GRBL is in alarm: {describe_alarm(self.link.alarm or 0)}")
            if time.monotonic() > deadline:
                raise GrblFault("the move took longer than its estimate plus move_margin_s")
            reason = self._abort_reason()
            if reason:
                raise GrblFault(reason)
            time.sleep(self.params.poll_interval_s)  # polling cadence; GRBL asks for at most ~10 Hz of ?

    # -- faults -------------------------------------------------------------------------------------
    def _recover(self, problem: str) -> tuple[float, float, bool, str]:
        """After a fault: bring the controller to rest, read where it truly is, never resend."""
        p = self.params
        self.counts["faults"] += 1
        withdraw = self._abort == "withdraw"
        try:
            if self.link.lost:
                self._reconnect()
                problem += "; reconnected, the move was not resent"
            elif self.link.alarm:
                code = self.link.alarm
                self.counts["alarms"] += 1
                self.alarm_detail = describe_alarm(code)
                status = self.link.request_status(p.status_timeout_s)
                if status is not None:
                    self._note(status)
                x, y = self._pose()
                return (
                    x,
                    y,
                    False,
                    (
                        f"GRBL raised {self.alarm_detail}; stopped at ({x:.3f}, {y:.3f}) mm (its status "
                        "report); the move was not resent. Clear the cause, then restart motor_command "
                        "(it homes or unlocks at start)"
                    ),
                )
            else:
                self._halt()
                if withdraw:
                    self._lift()
        except (GrblFault, ModuleError) as exc:
            x, y = self._pose()
            return (
                x,
                y,
                False,
                f"{problem}; recovery failed ({exc}); last known position ({x:.3f}, {y:.3f}) mm",
            )
        x, y = self._pose()
        return x, y, False, f"{problem}; at ({x:.3f}, {y:.3f}) mm by the controller's status report"

    def _halt(self) -> None:
        """Feed hold, wait until stopped, soft reset: motion and buffers gone, position kept, no alarm."""
        p = self.params
        end = time.monotonic() + p.recover_timeout_s
        # A controller that stopped answering gets asked until it answers again or the time is up.
        while True:
            self.link.realtime(REALTIME_HOLD)
            status = self.link.request_status(p.status_timeout_s)
            if status is not None and (status.held or status.idle or status.state == "Alarm"):
                break
            if self.link.lost:
                raise GrblFault(self.link.lost)
            if time.monotonic() > end:
                raise GrblFault(f"GRBL did not come to a stop within {p.recover_timeout_s:g} s")
        self.counts["holds"] += 1
        seen = self.link.banners
        self.link.realtime(REALTIME_RESET)
        if not self.link.wait_banner(seen, p.banner_timeout_s):
            raise GrblFault("GRBL did not answer the soft reset")
        self.counts["resets"] += 1
        status = self.link.request_status(p.status_timeout_s)
        if status is None:
            raise GrblFault("GRBL sent no status report after the soft reset")
        self._note(status)
        if status.state == "Alarm":
            code = self.link.alarm or 3
            self.alarm_detail = describe_alarm(code)
            raise GrblFault(f"GRBL came back in {self.alarm_detail}")
        self.link.alarm = None

    def _lift_deadline(self) -> float:
        """When a lift to the travel height from the last known z must be over (at the z feed, a bound)."""
        p = self.params
        return (
            time.monotonic() + abs(self.machine[2] - p.z_travel_mm) / (p.feed_z_mm_min / 60) + p.move_margin_s
        )

    def _lift(self) -> None:
        p = self.params
        deadline = self._lift_deadline()
        saved, self._abort = self._abort, ""
        try:
            self._send_all([f"G53 G0 Z{p.z_travel_mm:.3f}", "G4 P0"], deadline)
            self._settle(deadline)
        finally:
            self._abort = saved

    def _reconnect(self) -> None:
        p = self.params
        log.warning("grbl: %s; reopening %s for up to %g s", self.link.lost, p.port, p.recover_timeout_s)
        self.link.close()
        before = self.link.banners
        deadline = time.monotonic() + p.recover_timeout_s
        try:
            self.link.connect(deadline=deadline)
        except ModuleError as exc:
            raise ModuleError(
                f"{exc} (the controller did not come back within {p.recover_timeout_s:g} s; "
                "check the cable, then restart motor_command)"
            ) from None
        self.counts["reconnects"] += 1
        self.link.alarm = None
        # Opening resets the board (or the handshake soft-resets it): whatever it was doing has stopped.
        self._handshake(banners_before=before)

    def withdraw(self) -> None:
        self._emergency("withdraw")

    def stop(self) -> None:
        self._emergency("stop")

    def _emergency(self, kind: str) -> None:
        if not self.busy:
            return
        self._abort = kind
        try:
            self.link.realtime(REALTIME_HOLD)  # at once, from the caller's thread: the worker may be waiting
        except GrblFault as exc:
            log.warning("grbl: feed hold could not be sent: %s", exc)
