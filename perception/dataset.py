"""The tactile dataset: one collection session of taps over edge angles and offsets.

The file format is the project's contract (``docs/perception.md`` of the shared docs): one ``.npz`` per
session holding

=====================  =======  ========================================  ==============================
key                    dtype    shape                                     meaning
=====================  =======  ========================================  ==============================
``taps``               uint8    (n_angles, n_taps, n_taxels, n_samples)   pressure, 0 = no contact
``angles_deg``         float64  (n_angles,)                               edge angle of each row
``offsets_mm``         float64  (n_taps,)                                 offset of each tap, increasing
``taps_per_position``  int64    ()                                        taps in one position class
``sample_rate_hz``     float64  ()                                        sampling rate
``meta`` (optional)    str      ()                                        a JSON object
=====================  =======  ========================================  ==============================

Any sizes that satisfy the shapes are accepted. Consecutive groups of ``taps_per_position`` taps form one
**position class**, so ``n_taps`` must be a multiple of it. Angles must lie in [0, 360) and increase; offsets
must increase. Keys other than these are ignored, so newer writers may add arrays without breaking readers.
"""

from __future__ import annotations

import json
import os
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from tactile_mw.errors import DataError
from tactile_mw.files import atomic_file

REQUIRED_KEYS = ("taps", "angles_deg", "offsets_mm", "taps_per_position", "sample_rate_hz")
META_KEY = "meta"
#: What reading a damaged ``.npz`` raises: a bad zip structure or CRC, a corrupt deflate stream, a cut
#: file, a bad ``.npy`` header or an unknown compression method.
UNREADABLE_ARCHIVE = (zipfile.BadZipFile, zlib.error, OSError, ValueError, EOFError, NotImplementedError)


@dataclass(frozen=True, eq=False)
class TactileDataset:
    """One session of taps, validated on construction (a bad field raises :class:`DataError` naming it).

    ``meta`` is free-form JSON-serialisable information (sensor, generator parameters, date). One entry has a
    meaning for the library: ``edge_offset_mm``, the tap offset at which the edge lies under the fingertip's
    centre; without it the middle of the offset range is assumed (see :attr:`edge_offset_mm`).
    """

    taps: npt.NDArray[np.uint8]
    angles_deg: npt.NDArray[np.float64]
    offsets_mm: npt.NDArray[np.float64]
    taps_per_position: int
    sample_rate_hz: float
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _validate_taps(self.taps)
        n_angles, n_taps = self.taps.shape[:2]
        _validate_vector("angles_deg", self.angles_deg, n_angles, "n_angles = taps.shape[0]")
        if np.any(self.angles_deg < 0.0) or np.any(self.angles_deg >= 360.0):
            raise DataError("angles_deg: every angle must lie in [0, 360) degrees")
        _validate_vector("offsets_mm", self.offsets_mm, n_taps, "n_taps = taps.shape[1]")
        tpp = self.taps_per_position
        if isinstance(tpp, bool) or not isinstance(tpp, int | np.integer) or tpp < 1:
            raise DataError(f"taps_per_position: must be a positive integer, got {tpp!r}")
        if n_taps % tpp != 0:
            raise DataError(
                f"taps_per_position: n_taps = {n_taps} is not a multiple of taps_per_position = {tpp}; "
                "every position class needs the same number of taps"
            )
        rate = self.sample_rate_hz
        if isinstance(rate, bool) or not isinstance(rate, float | int | np.floating) or not rate > 0.0:
            raise DataError(f"sample_rate_hz: must be a positive number, got {rate!r}")
        if not np.isfinite(rate):
            raise DataError(f"sample_rate_hz: must be finite, got {rate!r}")
        if not isinstance(self.meta, dict):
            raise DataError(f"meta: must be a JSON object (a dict), got {type(self.meta).__name__}")
        object.__setattr__(self, "taps_per_position", int(tpp))
        object.__setattr__(self, "sample_rate_hz", float(rate))

    # --- sizes -------------------------------------------------------------------------------------------
    @property
    def n_angles(self) -> int:
        return int(self.taps.shape[0])

    @property
    def n_taps(self) -> int:
        return int(self.taps.shape[1])

    @property
    def n_taxels(self) -> int:
        return int(self.taps.shape[2])

    @property
    def n_samples(self) -> int:
        return int(self.taps.shape[3])

    @property
    def n_positions(self) -> int:
        """Position classes per angle: ``n_taps / taps_per_position``."""
        return self.n_taps // self.taps_per_position

    @property
    def n_classes(self) -> int:
        return self.n_angles * self.n_positions

    # --- geometry of the classes -------------------------------------------------------------------------
    @property
    def position_centres_mm(self) -> npt.NDArray[np.float64]:
        """The mean offset of the taps of each position class, shape (n_positions,)."""
        grouped = self.offsets_mm.reshape(self.n_positions, self.taps_per_position)
        return np.asarray(grouped.mean(axis=1), dtype=np.float64)

    @property
    def position_width_mm(self) -> float:
        """Spacing of the position classes (1 mm in the thesis); 0 with a single position class."""
        return class_spacing_mm(self.position_centres_mm)

    @property
    def edge_offset_mm(self) -> float:
        """The offset at which the edge lies under the fingertip's centre.

        Read from ``meta["edge_offset_mm"]`` when the writer knew it (the synthetic generator does);
        otherwise the middle of the offset range, as for the thesis's collection (18 mm from full contact to
        the air, the edge half way).
        """
        value = self.meta.get("edge_offset_mm")
        if isinstance(value, int | float) and not isinstance(value, bool) and np.isfinite(value):
            return float(value)
        return float(0.5 * (self.offsets_mm[0] + self.offsets_mm[-1]))

    def class_taps(self, angle_index: int, position_index: int) -> npt.NDArray[np.uint8]:
        """The taps of one class, shape (taps_per_position, n_taxels, n_samples)."""
        start = position_index * self.taps_per_position
        return self.taps[angle_index, start : start + self.taps_per_position]

    def nearest_angle_index(self, angle_deg: float) -> int:
        """Index of the angle class nearest to ``angle_deg`` on the circle."""
        distance = np.abs((self.angles_deg - angle_deg + 180.0) % 360.0 - 180.0)
        return int(np.argmin(distance))

    def nearest_position_index(self, offset_mm: float) -> int:
        """Position class of the tap nearest to ``offset_mm``; offsets beyond the range take the end class."""
        tap = int(np.argmin(np.abs(self.offsets_mm - offset_mm)))
        return tap // self.taps_per_position

    def summary(self) -> dict[str, Any]:
        """Plain-data description, for ``tmw dataset info`` and reports."""
        taps = self.taps
        return {
            "shape": list(taps.shape),
            "n_angles": self.n_angles,
            "n_taps": self.n_taps,
            "n_taxels": self.n_taxels,
            "n_samples": self.n_samples,
            "taps_per_position": self.taps_per_position,
            "n_positions": self.n_positions,
            "n_classes": self.n_classes,
            "angles_deg": [float(self.angles_deg[0]), float(self.angles_deg[-1])],
            "offsets_mm": [float(self.offsets_mm[0]), float(self.offsets_mm[-1])],
            "position_width_mm": self.position_width_mm,
            "edge_offset_mm": self.edge_offset_mm,
            "sample_rate_hz": self.sample_rate_hz,
            "tap_duration_s": self.n_samples / self.sample_rate_hz,
            "value_mean": float(taps.mean()),
            "value_max": int(taps.max()),
            "fraction_zero": float(np.count_nonzero(taps == 0) / taps.size),
            "meta": self.meta,
        }


# --- validation helpers ------------------------------------------------------------------------------------
def class_spacing_mm(centres: npt.NDArray[np.float64]) -> float:
    """The spacing of evenly spaced class centres; 0 with a single class."""
    if centres.size < 2:
        return 0.0
    return float((centres[-1] - centres[0]) / (centres.size - 1))


def _validate_taps(taps: object) -> None:
    if not isinstance(taps, np.ndarray):
        raise DataError(f"taps: must be a numpy array, got {type(taps).__name__}")
    if taps.dtype != np.uint8:
        raise DataError(f"taps: dtype must be uint8 (0..255 pressure counts), got {taps.dtype}")
    if taps.ndim != 4:
        raise DataError(
            f"taps: shape must be (n_angles, n_taps, n_taxels, n_samples), got {taps.ndim} dimensions "
            f"{taps.shape}"
        )
    if 0 in taps.shape:
        raise DataError(f"taps: every dimension must be non-empty, got shape {taps.shape}")


def _validate_vector(key: str, values: object, length: int, what: str) -> None:
    if not isinstance(values, np.ndarray):
        raise DataError(f"{key}: must be a numpy array, got {type(values).__name__}")
    if values.dtype != np.float64:
        raise DataError(f"{key}: dtype must be float64, got {values.dtype}")
    if values.shape != (length,):
        raise DataError(f"{key}: shape must be ({length},) to match {what}, got {values.shape}")
    if not np.all(np.isfinite(values)):
        raise DataError(f"{key}: values must be finite")
    if length > 1 and not np.all(np.diff(values) > 0.0):
        raise DataError(f"{key}: values must be strictly increasing")


def _scalar(key: str, array: npt.NDArray[Any], dtype: type[np.generic]) -> Any:
    if array.dtype != dtype:
        raise DataError(f"{key}: dtype must be {np.dtype(dtype).name}, got {array.dtype}")
    if array.shape != ():
        raise DataError(f"{key}: must be a scalar (shape ()), got shape {array.shape}")
    return array.item()


# --- file I/O ----------------------------------------------------------------------------------------------
#: How a file numpy can read begins: a zip archive (.npz; an empty one), or a single array (.npy).
_ZIP_MAGIC = b"PK\x03\x04"
_EMPTY_ZIP_MAGIC = b"PK\x05\x06"
_NPY_MAGIC = b"\x93NUM"
_NUMPY_MAGICS = (_ZIP_MAGIC, _EMPTY_ZIP_MAGIC, _NPY_MAGIC)


def load_dataset(path: str | os.PathLike[str]) -> TactileDataset:
    """Read and validate a dataset file; any defect raises :class:`DataError` naming the key."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such dataset file (create one with `tmw dataset synth --out DIR`)")
    try:
        # The file is opened here, so it is closed whatever numpy raises on a damaged archive.
        with path.open("rb") as stream:
            start = stream.read(len(_ZIP_MAGIC))
            if start not in _NUMPY_MAGICS:
                # numpy would take it for a pickle and suggest loading it unsafely.
                raise ValueError(f"not an .npz archive: it begins {start!r}" if start else "an empty file")
            stream.seek(0)
            archive = np.load(stream, allow_pickle=False)
            if not isinstance(archive, np.lib.npyio.NpzFile):
                raise ValueError("a single .npy array, not an .npz archive of named arrays")
            with archive:
                arrays = {name: archive[name] for name in archive.files}
    except UNREADABLE_ARCHIVE as error:
        # A damaged archive fails deep in zipfile, zlib or numpy's header parser, each its own way.
        detail = str(error) or type(error).__name__
        raise DataError(
            f"{path} is not a readable dataset ({detail}): regenerate it with "
            "`tmw dataset synth --out DIR` or copy it again"
        ) from error
    missing = [key for key in REQUIRED_KEYS if key not in arrays]
    if missing:
        raise DataError(
            f"{path}: missing key(s) {', '.join(missing)}; a dataset needs {', '.join(REQUIRED_KEYS)}"
        )
    meta: dict[str, Any] = {}
    if META_KEY in arrays:
        meta_array = arrays[META_KEY]
        if meta_array.shape != () or meta_array.dtype.kind != "U":
            raise DataError(f"{path}: meta: must be a JSON string (a 0-d str array), got {meta_array.dtype}")
        try:
            meta = json.loads(str(meta_array.item()))
        except json.JSONDecodeError as error:
            raise DataError(f"{path}: meta: not valid JSON ({error})") from error
        if not isinstance(meta, dict):
            raise DataError(f"{path}: meta: must be a JSON object, got {type(meta).__name__}")
    try:
        return TactileDataset(
            taps=arrays["taps"],
            angles_deg=arrays["angles_deg"],
            offsets_mm=arrays["offsets_mm"],
            taps_per_position=_scalar("taps_per_position", arrays["taps_per_position"], np.int64),
            sample_rate_hz=_scalar("sample_rate_hz", arrays["sample_rate_hz"], np.float64),
            meta=meta,
        )
    except DataError as error:
        raise DataError(f"{path}: {error}") from None


def save_dataset(dataset: TactileDataset, path: str | os.PathLike[str]) -> Path:
    """Write ``dataset`` to ``path`` atomically (a temporary file in the same folder, then a rename).

    A reader never sees a half-written file, and two processes writing the same file cannot corrupt it.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        meta_json = json.dumps(dataset.meta, sort_keys=True)
    except (TypeError, ValueError) as error:
        raise DataError(f"meta: not JSON-serialisable ({error})") from error
    arrays: dict[str, Any] = {
        "taps": dataset.taps,
        "angles_deg": dataset.angles_deg,
        "offsets_mm": dataset.offsets_mm,
        "taps_per_position": np.asarray(dataset.taps_per_position, dtype=np.int64),
        "sample_rate_hz": np.asarray(dataset.sample_rate_hz, dtype=np.float64),
        META_KEY: np.asarray(meta_json),
    }
    with atomic_file(path, sync=False) as stream:
        np.savez_compressed(stream, **arrays)
    return path
