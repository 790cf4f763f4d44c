"""A GRBL 1.1 controller on a pseudo-terminal, for testing the ``grbl`` backend without a machine.

What it models, after GRBL 1.1's serial interface:

- the banner (``Grbl 1.1h ['$' for help]``) when the port is opened (the Arduino's reset on DTR) and on a
  soft reset (0x18); ``[MSG:'$H'|'$X' to unlock]`` and the Alarm state when homing is required;
- a 128-byte receive buffer: bytes beyond it are dropped, as GRBL's serial interrupt drops them, and every
  overflow is counted (a streaming host that overflows it is broken);
- lines executed in order: motions go to a 16-block planner and are acknowledged as they enter it; ``G4``
  waits for the planner to empty, dwells, then answers (the main loop reads nothing meanwhile);
- motion in real time at the programmed feed rate (``time_scale`` speeds the clock up), status reports
  ``<Idle|MPos:x,y,z|FS:f,0>``, feed hold (``!``, stops then ``Hold:0``), resume (``~``), soft reset
  (stops at once; in motion it loses position: ``ALARM:3``), ``$H``, ``$X``, ``$G``;
- a baud rate other than its own: the host hears garbage and is not understood;
- faults: an alarm mid-move, a dropped ``ok``, a stall (the link freezes both ways), a disconnect (the device
  node disappears and comes back under a new pty, re-pointed by a stable symlink, as udev does).

The machine's position survives resets here (a real board keeps it across a soft reset, not a power cycle).
Every executed line is logged in ``executed`` with its execution count, so tests can check none ran twice.
"""

from __future__ import annotations

import math
import re
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

from tests.hardware.pty_device import PtyDevice

BANNER = b"\r\nGrbl 1.1h ['$' for help]\r\n"
UNLOCK_MSG = b"[MSG:'$H'|'$X' to unlock]\r\n"
PLANNER_BLOCKS = 16


@dataclass
class Block:
    target: tuple[float, float, float]
    feed_mm_min: float
    line: str
    rapid: bool = False


@dataclass
class Faults:
    """Armed faults; each fires once."""

    alarm_at_fraction: float | None = None  # of the next XY motion
    alarm_code: int = 1
    drop_oks: int = 0  # the next n oks are not sent
    drop_ok_for: str | None = None  # or: drop the ok of the next line matching this regex
    stall_s: float = 0.0  # at the next XY motion's midpoint, the link freezes for this long
    disconnect_s: float = 0.0  # at the next XY motion's midpoint, the device goes away for this long
    error_for: str | None = None  # answer the next line matching this regex with error_code
    error_code: int = 33
    fired: list[str] = field(default_factory=list)


class GrblEmulator(PtyDevice):
    def __init__(
        self,
        *,
        baud: int = 115200,
        time_scale: float = 1.0,
        homing_required: bool = False,
        link: Path | None = None,
        start: tuple[float, float, float] = (0.0, 0.0, 0.0),
        home: tuple[float, float, float] = (0.0, 0.0, 0.0),
        rx_buffer: int = 128,
        rapid_mm_min: float = 5000.0,
        boot_s: float = 0.05,
    ) -> None:
        super().__init__(baud, link, "grbl-emulator")
        self.time_scale = time_scale
        self.homing_required = homing_required
        self.home = home
        self.rx_size = rx_buffer
        self.rapid_mm_min = rapid_mm_min
        self.boot_s = boot_s
        self.faults = Faults()
        self.pos = list(start)
        self.state = "Alarm" if homing_required else "Idle"
        self.alarm: int | None = None
        self.rx: bytearray = bytearray()
        self.planner: deque[Block] = deque()
        self.block_start: tuple[float, float, float] | None = None
        self.block_done_mm = 0.0
        self.hold = False
        self.dwell_until: float | None = None
        self.dwell_line = ""
        self.waiting_sync: str | None = None  # a G4 waiting for the planner to empty
        self.homing_until: float | None = None
        self.feed = 0.0
        self.feed_word: float | None = None
        self.overflows = 0
        self.executed: list[str] = []
        self.received_lines: list[str] = []
        self.received_at: list[float] = []  # monotonic time each received line was read
        self.holds_at: list[float] = []  # monotonic time of each feed hold
        self.max_rx_fill = 0
        self.resets = 0
        self.frozen_until = 0.0
        self.boot_at: float | None = None
        self._out = bytearray()

    # -- setup ----------------------------------------------------------------------------------------
    # -- what tests look at ---------------------------------------------------------------------------
    def position(self) -> tuple[float, float, float]:
        with self.lock:
            return (self.pos[0], self.pos[1], self.pos[2])

    def times_executed(self, line: str) -> int:
        with self.lock:
            return self.executed.count(line)

    def motions(self) -> list[str]:
        with self.lock:
            return [line for line in self.executed if " G1 " in f" {line} " or " G0 " in f" {line} "]

    # -- the loop ---------------------------------------------------------------------------------------
    def _run(self) -> None:
        last = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            dt = (now - last) * self.time_scale
            last = now
            with self.lock:
                self._link_events(now)
                incoming = self._read()
                for byte in incoming:
                    self._byte(byte)
                self._protocol(now)
                self._motion(dt, now)
                self._flush()
            time.sleep(0.001)  # the emulator's tick: 1 ms of machine time resolution is plenty

    def _link_events(self, now: float) -> None:
        if not self._plugged(now):
            return
        if self.boot_at is not None and now >= self.boot_at:
            self.boot_at = None
            self._reset(power_up=True)

    def _read(self) -> bytes:
        data, just_opened = self._poll()
        if just_opened:
            self.boot_at = time.monotonic() + self.boot_s  # DTR resets the Arduino: banner after boot
        if not data:
            return b""
        if time.monotonic() < self.frozen_until:
            return b""  # a frozen link loses what is sent
        if not self._baud_matches():
            return b""  # framing errors: nothing GRBL can parse
        return data

    def _send(self, data: bytes) -> None:
        self._out += data

    def _flush(self) -> None:
        if self._out and time.monotonic() >= self.frozen_until:  # a frozen link loses what it sends too
            self._write(
                bytes(self._out) if self._baud_matches() else bytes(b ^ 0xA5 | 0x80 for b in self._out)
            )
        self._out.clear()

    # -- bytes and lines --------------------------------------------------------------------------------
    def _byte(self, byte: int) -> None:
        if byte == ord("?"):
            self._send(self._status().encode() + b"\r\n")
        elif byte == ord("!"):
            self.holds_at.append(time.monotonic())
            if self.state in ("Run", "Jog") or (self.planner and self.state == "Idle"):
                self.hold = True
                self.state = "Hold"
        elif byte == ord("~"):
            if self.state == "Hold":
                self.hold = False
                self.state = "Run" if self.planner else "Idle"
        elif byte == 0x18:
            self._reset()
        elif len(self.rx) >= self.rx_size - 1:
            self.overflows += 1  # GRBL's serial ISR drops a byte when its ring buffer is full
        else:
            self.rx.append(byte)
            self.max_rx_fill = max(self.max_rx_fill, len(self.rx))

    def _status(self) -> str:
        x, y, z = self.pos
        # The emulator stops at once on a feed hold (no deceleration phase): always Hold:0.
        state = "Hold:0" if self.state == "Hold" else self.state
        return f"<{state}|MPos:{x:.3f},{y:.3f},{z:.3f}|FS:{self.feed:.0f},0>"

    def _reset(self, power_up: bool = False) -> None:
        """Soft reset (0x18), or the Arduino's reset when the port is opened (``power_up``)."""
        if self.state in ("Run", "Home") and not self.hold:
            self.alarm = 3  # reset while in motion: GRBL cannot guarantee the position
        was_alarm = self.state == "Alarm"
        self.rx.clear()
        self.planner.clear()
        self.block_start = None
        self.dwell_until = None
        self.waiting_sync = None
        self.homing_until = None
        self.hold = False
        self.feed = 0.0
        self.resets += 1
        self._send(BANNER)
        if self.alarm is not None or was_alarm or (power_up and self.homing_required):
            self.state = "Alarm"
            self._send(UNLOCK_MSG)
        else:
            self.state = "Idle"

    def _ok(self, line: str) -> None:
        f = self.faults
        if f.drop_oks > 0:
            f.drop_oks -= 1
            f.fired.append(f"dropped ok of {line!r}")
            return
        if f.drop_ok_for is not None and re.match(f.drop_ok_for, line):
            f.drop_ok_for = None
            f.fired.append(f"dropped ok of {line!r}")
            return
        self._send(b"ok\r\n")

    def _protocol(self, now: float) -> None:
        if self.homing_until is not None:
            if now < self.homing_until:
                return
            self.homing_until = None
            self.pos = list(self.home)
            self.state = "Idle"
            self.alarm = None
            self.executed.append("$H")
            self._ok("$H")
        if self.waiting_sync is not None:
            if self.planner or self.block_start is not None:
                return
            if self.dwell_until is None:
                seconds = _word(self.waiting_sync, "P") or 0.0
                self.dwell_until = now + seconds / self.time_scale
            if now < self.dwell_until:
                return
            line = self.waiting_sync
            self.waiting_sync = None
            self.dwell_until = None
            self.executed.append(line)
            self._ok(line)
        while b"\n" in self.rx or b"\r" in self.rx:
            if len(self.planner) >= PLANNER_BLOCKS:
                return  # the main loop waits for room in the planner before reading on
            end = min(i for i in (self.rx.find(b"\n"), self.rx.find(b"\r")) if i >= 0)
            raw = bytes(self.rx[:end])
            del self.rx[: end + 1]
            line = raw.decode("ascii", errors="replace").strip()
            if not line:
                continue
            self.received_lines.append(line)
            self.received_at.append(time.monotonic())
            self._execute(line, now)
            if self.waiting_sync is not None or self.homing_until is not None:
                return

    def _execute(self, line: str, now: float) -> None:
        upper = line.upper()
        if self.faults.error_for is not None and re.match(self.faults.error_for, line):
            self.faults.error_for = None
            self.faults.fired.append(f"error:{self.faults.error_code} for {line!r}")
            self._send(f"error:{self.faults.error_code}\r\n".encode())
            return
        if upper.startswith("$"):
            self._system(upper, now)
            return
        if self.state == "Alarm":
            self._send(b"error:9\r\n")
            return
        if re.search(r"\bG4\b", upper):
            self.waiting_sync = line
            return
        motion = re.search(r"\bG([01])\b", upper)
        if motion is None:
            if re.fullmatch(r"(G(21|90|94|17|54)\s*)+", upper):
                self.executed.append(line)
                self._ok(line)
            else:
                self._send(b"error:20\r\n")
            return
        target = list(self.planner[-1].target if self.planner else self.pos)
        for i, axis in enumerate("XYZ"):
            value = _word(upper, axis)
            if value is not None:
                target[i] = value
        rapid = motion.group(1) == "0"
        feed = _word(upper, "F")
        if feed is not None:
            self.feed_word = feed
        feed_rate = self.rapid_mm_min if rapid else self.feed_word
        if feed_rate is None:
            self._send(b"error:22\r\n")
            return
        self.planner.append(Block((target[0], target[1], target[2]), feed_rate, line, rapid))
        self.executed.append(line)
        if not self.hold:
            self.state = "Run"
        self._ok(line)

    def _system(self, line: str, now: float) -> None:
        if line == "$H":
            if self.state not in ("Idle", "Alarm"):
                self._send(b"error:8\r\n")
                return
            self.state = "Home"
            self.homing_until = now + 0.5 / self.time_scale
        elif line == "$X":
            if self.state == "Alarm":
                self.state = "Idle"
                self.alarm = None
                self._send(b"[MSG:Caution: Unlocked]\r\n")
            self.executed.append("$X")
            self._ok("$X")
        elif line == "$G":
            self._send(b"[GC:G0 G54 G17 G21 G90 G94 M5 M9 T0 F0 S0]\r\n")
            self._ok("$G")
        else:
            self._send(b"error:3\r\n")

    # -- motion -----------------------------------------------------------------------------------------
    def _motion(self, dt: float, now: float) -> None:
        if self.hold or self.state not in ("Run",):
            if self.state == "Run" and not self.planner:
                self.state = "Idle"
            return
        remaining = dt
        while remaining > 0 and self.planner:
            block = self.planner[0]
            if self.block_start is None:
                self.block_start = (self.pos[0], self.pos[1], self.pos[2])
                self.block_done_mm = 0.0
            length = math.dist(self.block_start, block.target)
            speed = block.feed_mm_min / 60.0
            self.feed = block.feed_mm_min
            step = speed * remaining
            if self.block_done_mm + step >= length:
                remaining -= (length - self.block_done_mm) / speed if speed > 0 else remaining
                self.pos = list(block.target)
                self.planner.popleft()
                self.block_start = None
                continue
            self.block_done_mm += step
            fraction = self.block_done_mm / length
            self.pos = [s + (t - s) * fraction for s, t in zip(self.block_start, block.target, strict=True)]
            remaining = 0.0
            if self._faults_mid_block(block, fraction, now):
                return
        if not self.planner:
            self.state = "Idle"
            self.feed = 0.0

    def _faults_mid_block(self, block: Block, fraction: float, now: float) -> bool:
        f = self.faults
        xy_motion = self.block_start is not None and math.dist(self.block_start[:2], block.target[:2]) > 0
        if not xy_motion:
            return False
        if f.alarm_at_fraction is not None and fraction >= f.alarm_at_fraction:
            f.alarm_at_fraction = None
            f.fired.append(f"ALARM:{f.alarm_code} at {self.pos}")
            self.alarm = f.alarm_code
            self.state = "Alarm"
            self.planner.clear()
            self.block_start = None
            self.rx.clear()
            self.waiting_sync = None
            self._send(f"ALARM:{f.alarm_code}\r\n".encode())
            return True
        if f.stall_s and fraction >= 0.5:
            f.fired.append(f"stall for {f.stall_s} s at {self.pos}")
            self.frozen_until = now + f.stall_s
            f.stall_s = 0.0
        if f.disconnect_s and fraction >= 0.5 and self.master is not None:
            f.fired.append(f"disconnect for {f.disconnect_s} s at {self.pos}")
            self._unplug(now, f.disconnect_s)
            f.disconnect_s = 0.0
        return False


def _word(line: str, letter: str) -> float | None:
    match = re.search(rf"{letter}\s*(-?\d+(?:\.\d*)?)", line)
    return float(match.group(1)) if match is not None else None
