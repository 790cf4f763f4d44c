"""Sensor backend ``serial``: a microcontroller tactile board streaming taxel frames over a serial port.

The board sends one frame per sample (50 Hz) in the format of docs/hardware.md ("The frame format"):

====== ======= ===========================================================================
offset size    field
====== ======= ===========================================================================
0      2       sync: 0xA5 0x5A
2      1       version: 1
3      1       value type: 0 = uint8, 1 = uint16 little-endian
4      1       taxel count N (1..255)
5      2       sequence number, uint16 little-endian, +1 per frame, wrapping
7      N or 2N values, taxel order
7+P    2       CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) of bytes 2 .. 7+P-1, little-endian
====== ======= ===========================================================================

Frames that fail are counted by reason and dropped, never turned into taps: ``crc`` (checksum wrong),
``truncated`` (a new frame's sync came before this one ended), ``bad_header`` (unknown version or value
type, or a taxel count other than configured), ``out_of_order`` (a sequence number at or just before the
last one). Frames missing from the sequence are counted as ``lost``; a short gap is filled by holding the
last frame, so a tap keeps its timing; a longer gap discards the tap being recorded.

Taps come from the stream as the ``yarp`` backend cuts them (:class:`TapSegmenter`: onset over
``start_threshold``, ``samples`` frames from ``pre_samples`` before it). Each tap carries the id of the motor
command that was moving when the tap began (from motor command's state), so the tactile sensor module
stamps it with that command's pose, as with the simulated sensor. With ``trigger: command`` (the default)
a tap the robot made without touching anything (over the air) is a tap too, as in the simulation: when
motor command reports ``tapped`` and no press began, the last ``samples`` frames are delivered for it.
"""

from __future__ import annotations

import binascii
import functools
import logging
import struct
import threading
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import serial
from pydantic import Field, model_validator

from modules.backends import BackendParams, SensorBackend
from modules.messages import MotorState, SkinTap
from modules.serial_link import open_port, reopen_port
from modules.tactile_sensor.yarp_skin import TapSegmenter
from tactile_mw.errors import ModuleError
from tactile_mw.node import NodeProtocol
from tactile_mw.rpc import Executor

log = logging.getLogger("modules.tactile_sensor.serial_board")

SYNC = b"\xa5\x5a"
VERSION = 1
HEADER = struct.Struct("<2sBBBH")  # sync, version, value type, taxel count, sequence
CRC_SIZE = 2
VALUE_TYPES: dict[int, np.dtype[Any]] = {0: np.dtype("<u1"), 1: np.dtype("<u2")}
#: A sequence number this far behind the last one is a late frame; further back, the board restarted.
REORDER_WINDOW = 64
#: Frames read at once while no tap is being recorded (the read timeout caps the wait).
QUIET_READ_FRAMES = 8
#: A jump forward of more frames than this (80 s at 50 Hz) is a board that restarted, not frames lost.
RESTART_JUMP = 4096
BAD_REASONS = ("crc", "truncated", "bad_header", "out_of_order")


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final xor (check: 0x29B1)."""
    return binascii.crc_hqx(data, 0xFFFF)


def encode_frame(sequence: int, values: npt.ArrayLike, value_type: int = 0) -> bytes:
    """One frame of the board's format (what the firmware sketch in docs/hardware.md sends)."""
    array = np.asarray(values).astype(VALUE_TYPES[value_type])
    body = HEADER.pack(SYNC, VERSION, value_type, array.size, sequence & 0xFFFF)[2:] + array.tobytes()
    return SYNC + body + struct.pack("<H", crc16(body))


@dataclass(frozen=True)
class Frame:
    sequence: int
    values: npt.NDArray[Any]


class FrameParser:
    """Bytes in, good frames out; bad frames counted in ``bad`` by reason, missing ones in ``lost``."""

    def __init__(self, n_taxels: int) -> None:
        self.n_taxels = n_taxels
        self.buffer = bytearray()
        self.bad = dict.fromkeys(BAD_REASONS, 0)
        self.frames = 0
        self.lost = 0
        self.noise_bytes = 0
        self.restarts = 0
        self.last_sequence: int | None = None
        self.last_bad_header = ""

    def feed(self, data: bytes) -> Iterator[tuple[Frame, int]]:
        """Yield ``(frame, missing)`` for each good frame, ``missing`` the frames lost just before it."""
        self.buffer += data
        while True:
            start = self.buffer.find(SYNC)
            if start < 0:
                # Keep a trailing first sync byte: the second may come in the next read.
                keep = 1 if self.buffer.endswith(SYNC[:1]) else 0
                self.noise_bytes += len(self.buffer) - keep
                del self.buffer[: len(self.buffer) - keep]
                return
            if start:
                self.noise_bytes += start
                del self.buffer[:start]
            if len(self.buffer) < HEADER.size:
                return
            _, version, value_type, count, sequence = HEADER.unpack_from(self.buffer)
            dtype = VALUE_TYPES.get(value_type)
            if version != VERSION or dtype is None or count != self.n_taxels:
                self.bad["bad_header"] += 1
                self.last_bad_header = f"version {version}, value type {value_type}, {count} taxels"
                del self.buffer[:2]
                continue
            total = HEADER.size + count * dtype.itemsize + CRC_SIZE
            if len(self.buffer) < total:
                return
            frame = bytes(self.buffer[:total])
            (crc,) = struct.unpack_from("<H", frame, total - CRC_SIZE)
            if crc != crc16(frame[2 : total - CRC_SIZE]):
                inner = frame.find(SYNC, 2)
                if inner > 0:
                    self.bad["truncated"] += 1
                    del self.buffer[:inner]
                else:
                    self.bad["crc"] += 1
                    del self.buffer[:total]
                continue
            del self.buffer[:total]
            missing = self._sequence(sequence)
            if missing is None:
                self.bad["out_of_order"] += 1
                continue
            self.frames += 1
            values = np.frombuffer(frame, dtype=dtype, count=count, offset=HEADER.size)
            yield Frame(sequence, values), missing

    def _sequence(self, sequence: int) -> int | None:
        """Frames missed before ``sequence``; None if it is a duplicate or a late frame."""
        last = self.last_sequence
        if last is None:
            self.last_sequence = sequence
            return 0
        delta = (sequence - last) & 0xFFFF
        if delta == 0 or delta > 0x10000 - REORDER_WINDOW:
            return None
        self.last_sequence = sequence
        if delta > RESTART_JUMP:  # no link loses minutes of frames silently: the board restarted its count
            self.restarts += 1
            return RESTART_JUMP  # more than any gap that may be bridged: a tap in progress is discarded
        self.lost += delta - 1
        return delta - 1


class SerialBoardParams(BackendParams):
    port: str = Field(default="/dev/ttyACM0", description="the board's serial device (or udev name)")
    baud: int = Field(default=115200, gt=0)
    n_taxels: int = Field(default=12, ge=1, le=255, description="taxels per frame")
    sample_rate_hz: float = Field(default=50.0, gt=0, description="the board's frame rate")
    zero_level: float = Field(default=0.0, description="the raw value of no pressure")
    full_scale: float | None = Field(
        default=None, description="the raw value that maps to 255 (default: 255 for uint8, 65535 for uint16)"
    )
    trigger: Literal["command", "contact"] = Field(
        default="command",
        description="a tap per robot tap, touching or not (command), or only per press (contact)",
    )
    quiet_after_frames: int = Field(
        default=10, ge=0, description="frames after the robot's tap with no press: a tap over the air"
    )
    samples: int = Field(default=100, ge=2, description="frames per tap (2 s at 50 Hz)")
    pre_samples: int = Field(default=5, ge=0)
    start_threshold: float = Field(default=5.0, ge=0, description="pressure that starts a tap")
    max_gap_frames: int = Field(
        default=3, ge=0, description="lost frames bridged by holding the last one; more discard the tap"
    )
    first_frame_timeout_s: float = Field(
        default=3.0, gt=0, description="at start, a good frame must come this soon"
    )
    silence_s: float = Field(default=1.0, gt=0, description="no frame for this long: the board is silent")
    reconnect_poll_s: float = Field(default=0.5, gt=0)

    @model_validator(mode="after")
    def _ordered(self) -> SerialBoardParams:
        if self.pre_samples >= self.samples:
            raise ValueError("pre_samples must be less than samples")
        if self.full_scale is not None and self.full_scale <= self.zero_level:
            raise ValueError("full_scale must be above zero_level")
        return self


class SerialBoard(SensorBackend):
    """A tactile board on a serial port: frames into taps, each stamped with the moving command's id."""

    Params = SerialBoardParams
    params: SerialBoardParams

    def __init__(self, params: SerialBoardParams) -> None:
        super().__init__(params)
        self.parser = FrameParser(params.n_taxels)
        self._segmenter = self._new_segmenter()
        self._moving = 0  # the command in motion, 0 when none
        self._in_tap = False  # mirrors the segmenter: a tap began and is not complete yet
        self._tap_command = 0
        self._tapped = 0  # the last command motor command reported tapped
        self._delivered = 0  # the latest command a tap was delivered for
        self._history: deque[npt.NDArray[np.float64]] = deque(maxlen=params.samples)
        self._history_of = 0  # the command whose motion the history holds
        self._await_release = False  # a tap's window ended while still pressed
        self._quiet_for = 0  # the tapped command frames are being counted for, with no press yet
        self._quiet_frames = 0
        self._last: npt.NDArray[np.float64] | None = None
        self._first = threading.Event()
        self._running = False
        self._serial: serial.Serial | None = None
        self._thread: threading.Thread | None = None
        self._call_soon: Executor  # the module thread's, given to open
        self.counts = {
            "taps": 0,
            "quiet_taps": 0,
            "extra_presses": 0,
            "filled_frames": 0,
            "discarded_taps": 0,
            "silences": 0,
            "reconnects": 0,
        }
        self.last_frame_at = 0.0

    def _new_segmenter(self) -> TapSegmenter:
        p = self.params
        return TapSegmenter(p.n_taxels, p.samples, p.pre_samples, p.start_threshold)

    # -- lifecycle ----------------------------------------------------------------------------------
    def open(self, node: NodeProtocol, call_soon: Executor) -> None:
        p = self.params
        self._call_soon = call_soon
        self._serial = open_port(p.port, p.baud, read_timeout_s=0.05)
        self._running = True
        self._thread = threading.Thread(target=self._read_loop, name="serial-board", daemon=True)
        self._thread.start()
        if not self._first.wait(p.first_frame_timeout_s):
            detail = self._no_frame_detail()
            self.close()
            raise ModuleError(
                f"{p.port}: no valid frame at {p.baud} baud within {p.first_frame_timeout_s:g} s ({detail}); "
                "check params.baud and params.n_taxels, and that the board runs the tmw frame firmware "
                "(docs/hardware.md)"
            )

    def robot_state(self, state: MotorState) -> None:
        """The robot's motions, from the module's ``motor_state`` input. One int written on the module's
        thread; the reader thread only reads it."""
        if state.status == "moving":
            self._moving = state.command_id
            return
        if state.status == "tapped":
            self._tapped = state.command_id
        if state.command_id == self._moving:
            self._moving = 0

    def _no_frame_detail(self) -> str:
        q = self.parser
        heard = q.noise_bytes + sum(q.bad.values())
        if q.bad["bad_header"] and q.last_bad_header:
            return f"frames say {q.last_bad_header}; params.n_taxels is {self.params.n_taxels}"
        if not heard:
            return "heard nothing"
        bad = ", ".join(f"{n} {reason}" for reason, n in q.bad.items() if n)
        return f"heard {q.noise_bytes} bytes of noise" + (f" and bad frames: {bad}" if bad else "")

    def close(self) -> None:
        self._running = False
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        if self._serial is not None:
            self._serial.close()
            self._serial = None

    def status(self) -> dict[str, Any]:
        q = self.parser
        return {
            "frames": q.frames,
            "bad_frames": dict(q.bad),
            "lost_frames": q.lost,
            "noise_bytes": q.noise_bytes,
            "board_restarts": q.restarts,
            **self.counts,
        }

    # -- the stream ---------------------------------------------------------------------------------
    def _read_loop(self) -> None:
        p = self.params
        self.last_frame_at = time.monotonic()
        silent = False
        while self._running:
            link = self._serial
            try:
                if link is None:
                    raise serial.SerialException("not open")
                data = link.read(max(link.in_waiting, self._read_size()))
            except (serial.SerialException, OSError, TypeError) as exc:
                if not self._running:
                    return
                self._reconnect(str(exc))
                continue
            now = time.monotonic()
            if data:
                for frame, missing in self.parser.feed(data):
                    self.last_frame_at = now
                    self._first.set()
                    self._on_frame(frame, missing)
            if now - self.last_frame_at > p.silence_s and not silent:
                self.counts["silences"] += 1
                log.warning("serial board: no frame from %s for %.1f s", p.port, p.silence_s)
            silent = now - self.last_frame_at > p.silence_s

    def _read_size(self) -> int:
        """Bytes to wait for: a frame while a tap may end (its delivery waits on it), else several.

        The port buffers what is not read yet, so reading a quiet stream a few frames at a time (at most
        the read timeout late) loses nothing and wakes the thread less often; a tap's last frame is read
        as soon as it comes.
        """
        frame = HEADER.size + self.params.n_taxels + CRC_SIZE  # the smallest (uint8) frame
        tap_may_end = self._in_tap or self._tapped > self._delivered
        return frame if tap_may_end else frame * QUIET_READ_FRAMES

    def _reconnect(self, why: str) -> None:
        p = self.params
        log.warning("serial board: %s: %s; reopening", p.port, why)
        if self._serial is not None:
            self._serial.close()
            self._serial = None
        self._discard_tap()
        while self._running:
            try:
                self._serial = reopen_port(
                    p.port, p.baud, 0.05, time.monotonic() + p.reconnect_poll_s, p.reconnect_poll_s / 5
                )
            except ModuleError:
                continue
            self.counts["reconnects"] += 1
            self.parser.last_sequence = None  # a replugged board starts its count again
            log.warning("serial board: %s is back", p.port)
            return

    def _discard_tap(self) -> None:
        if self._in_tap:
            self.counts["discarded_taps"] += 1
            self._delivered = self._tap_command  # no stand-in tap over the air for a press that was lost
            self._await_release = True  # the rest of that press must not start a tap of its own
        self._segmenter = self._new_segmenter()
        self._in_tap = False
        self._last = None
        self._history.clear()

    def _scaled(self, values: npt.NDArray[Any]) -> npt.NDArray[np.float64]:
        p = self.params
        full = p.full_scale if p.full_scale is not None else float(np.iinfo(values.dtype).max)
        if full == 255.0 and p.zero_level == 0.0:
            return values.astype(np.float64)  # already on the tap scale: the common case, 50 times a second
        return (values.astype(np.float64) - p.zero_level) * (255.0 / (full - p.zero_level))

    def _on_frame(self, frame: Frame, missing: int) -> None:
        values = self._scaled(frame.values)
        if missing:
            if missing > self.params.max_gap_frames or self._last is None:
                self._discard_tap()
            else:
                for _ in range(missing):
                    self.counts["filled_frames"] += 1
                    self._push(self._last)
        self._push(values)
        self._last = values

    def _push(self, values: npt.NDArray[np.float64]) -> None:
        p = self.params
        pressed = float(values.max()) > p.start_threshold
        if self._moving and self._moving != self._history_of:
            self._history.clear()  # a new motion: earlier frames belong to earlier commands
            self._history_of = self._moving
        self._history.append(values)
        if self._await_release:
            if pressed:
                self._quiet_tap()
                return  # still pressed after its tap's window: one press, one tap
            self._await_release = False
        if not self._in_tap and pressed:
            # The segmenter's onset rule: the command moving now is the one whose press this is.
            self._in_tap = True
            # Frames may lag the robot's report: a press after "tapped" is that command's if it has none.
            late = self._tapped if self._tapped > self._delivered else 0
            self._tap_command = self._moving or late
        tap = self._segmenter.push(values)
        if tap is not None:
            self._in_tap = False
            self._await_release = True
            command = self._tap_command
            if p.trigger == "command" and command <= self._delivered:  # ids increase; 0: no command
                self.counts["extra_presses"] += 1  # outside the robot's taps, or a second press in one
            else:
                self._emit(tap, command)
        self._quiet_tap()

    def _quiet_tap(self) -> None:
        """``trigger: command``: the robot tapped and nothing pressed, so its window is a tap over the air."""
        tapped = self._tapped
        if (
            self.params.trigger != "command"
            or not tapped
            or tapped <= self._delivered  # command ids increase: this one, or a later one, has its tap
            or (self._in_tap and self._tap_command == tapped)
        ):
            return
        if self._quiet_for != tapped:
            self._quiet_for, self._quiet_frames = tapped, 0
        self._quiet_frames += 1
        if self._quiet_frames <= self.params.quiet_after_frames:
            return  # the board's frames may lag the robot's report: give a late press its chance
        self.counts["quiet_taps"] += 1
        recent = np.asarray(self._history).reshape(-1, self.params.n_taxels)
        if len(recent) == 0:
            recent = np.zeros((1, self.params.n_taxels))
        # A motion shorter than a tap window: the board's first reading of it stands for the time before.
        window = np.pad(recent, ((self.params.samples - len(recent), 0), (0, 0)), mode="edge")
        self._emit(np.rint(np.clip(window.T, 0, 255)).astype(np.uint8), tapped)

    def _emit(self, taxels: npt.NDArray[np.uint8], command_id: int) -> None:
        self._delivered = command_id
        self.counts["taps"] += 1
        skin = SkinTap(taxels=taxels, command_id=command_id, sample_rate_hz=self.params.sample_rate_hz)
        self._call_soon(functools.partial(self.deliver, skin))
