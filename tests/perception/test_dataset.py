"""The dataset file contract: round trip, and every kind of malformed file is rejected naming its key."""

from __future__ import annotations

import json
import os
import stat
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from perception.dataset import TactileDataset, load_dataset, save_dataset
from tactile_mw.errors import DataError

from .conftest import random_dataset


def _arrays(dataset: TactileDataset) -> dict[str, Any]:
    return {
        "taps": dataset.taps,
        "angles_deg": dataset.angles_deg,
        "offsets_mm": dataset.offsets_mm,
        "taps_per_position": np.asarray(dataset.taps_per_position, dtype=np.int64),
        "sample_rate_hz": np.asarray(dataset.sample_rate_hz, dtype=np.float64),
    }


def _write(path: Path, arrays: dict[str, Any]) -> Path:
    with path.open("wb") as stream:
        np.savez(stream, **arrays)
    return path


def test_round_trip_keeps_every_field(tmp_path: Path, small_dataset: TactileDataset) -> None:
    path = save_dataset(small_dataset, tmp_path / "set.npz")
    loaded = load_dataset(path)
    np.testing.assert_array_equal(loaded.taps, small_dataset.taps)
    np.testing.assert_array_equal(loaded.angles_deg, small_dataset.angles_deg)
    np.testing.assert_array_equal(loaded.offsets_mm, small_dataset.offsets_mm)
    assert loaded.taps_per_position == small_dataset.taps_per_position
    assert loaded.sample_rate_hz == small_dataset.sample_rate_hz
    assert loaded.meta == small_dataset.meta


def test_save_leaves_no_temporary_files(tmp_path: Path, small_dataset: TactileDataset) -> None:
    save_dataset(small_dataset, tmp_path / "set.npz")
    save_dataset(small_dataset, tmp_path / "set.npz")
    assert [p.name for p in tmp_path.iterdir()] == ["set.npz"]


@pytest.mark.parametrize("sizes", [(1, 1, 1, 1, 1), (3, 7, 1, 12, 100), (72, 2, 5, 2, 3)])
def test_any_consistent_sizes_work(tmp_path: Path, sizes: tuple[int, int, int, int, int]) -> None:
    n_angles, n_positions, taps_per_position, n_taxels, n_samples = sizes
    dataset = random_dataset(
        n_angles=n_angles,
        n_positions=n_positions,
        taps_per_position=taps_per_position,
        n_taxels=n_taxels,
        n_samples=n_samples,
    )
    loaded = load_dataset(save_dataset(dataset, tmp_path / "set.npz"))
    assert loaded.n_positions == n_positions
    assert loaded.n_classes == n_angles * n_positions
    assert loaded.taps.shape == (n_angles, n_positions * taps_per_position, n_taxels, n_samples)


def test_file_without_meta_loads(tmp_path: Path, small_dataset: TactileDataset) -> None:
    loaded = load_dataset(_write(tmp_path / "set.npz", _arrays(small_dataset)))
    assert loaded.meta == {}


@pytest.mark.parametrize("key", ["taps", "angles_deg", "offsets_mm", "taps_per_position", "sample_rate_hz"])
def test_missing_key_is_named(tmp_path: Path, small_dataset: TactileDataset, key: str) -> None:
    arrays = _arrays(small_dataset)
    del arrays[key]
    with pytest.raises(DataError, match=f"missing key.*{key}"):
        load_dataset(_write(tmp_path / "set.npz", arrays))


@pytest.mark.parametrize(
    ("key", "bad_value"),
    [
        ("taps", lambda a: a["taps"].astype(np.int16)),
        ("angles_deg", lambda a: a["angles_deg"].astype(np.float32)),
        ("offsets_mm", lambda a: a["offsets_mm"].astype(np.int64)),
        ("taps_per_position", lambda a: np.asarray(2, dtype=np.int32)),
        ("sample_rate_hz", lambda a: np.asarray(50, dtype=np.int64)),
    ],
)
def test_wrong_dtype_is_named(
    tmp_path: Path, small_dataset: TactileDataset, key: str, bad_value: Any
) -> None:
    arrays = _arrays(small_dataset)
    arrays[key] = bad_value(arrays)
    with pytest.raises(DataError, match=f"{key}: dtype"):
        load_dataset(_write(tmp_path / "set.npz", arrays))


@pytest.mark.parametrize(
    ("key", "bad_value", "message"),
    [
        ("taps", lambda a: a["taps"][0], "taps: shape"),
        ("taps", lambda a: a["taps"][:, :, :, :0], "taps: every dimension"),
        ("angles_deg", lambda a: a["angles_deg"][:-1], r"angles_deg: shape must be \(4,\)"),
        ("offsets_mm", lambda a: np.append(a["offsets_mm"], 9.0), r"offsets_mm: shape must be \(6,\)"),
        ("taps_per_position", lambda a: np.asarray(4, dtype=np.int64), "taps_per_position: n_taps = 6"),
        (
            "taps_per_position",
            lambda a: np.asarray(0, dtype=np.int64),
            "taps_per_position: must be a positive",
        ),
        (
            "taps_per_position",
            lambda a: np.asarray([2], dtype=np.int64),
            "taps_per_position: must be a scalar",
        ),
        ("sample_rate_hz", lambda a: np.asarray(-1.0), "sample_rate_hz: must be a positive"),
        ("sample_rate_hz", lambda a: np.asarray(np.inf), "sample_rate_hz: must be finite"),
        (
            "angles_deg",
            lambda a: a["angles_deg"][::-1].copy(),
            "angles_deg: values must be strictly increasing",
        ),
        ("angles_deg", lambda a: a["angles_deg"] + 300.0, r"angles_deg: every angle must lie in \[0, 360\)"),
        ("offsets_mm", lambda a: np.zeros(6), "offsets_mm: values must be strictly increasing"),
        ("offsets_mm", lambda a: np.full(6, np.nan), "offsets_mm: values must be finite"),
    ],
)
def test_inconsistent_file_is_rejected_naming_the_key(
    tmp_path: Path, small_dataset: TactileDataset, key: str, bad_value: Any, message: str
) -> None:
    arrays = _arrays(small_dataset)
    arrays[key] = bad_value(arrays)
    with pytest.raises(DataError, match=message):
        load_dataset(_write(tmp_path / "set.npz", arrays))


def test_bad_meta_is_rejected(tmp_path: Path, small_dataset: TactileDataset) -> None:
    arrays = _arrays(small_dataset)
    arrays["meta"] = np.asarray("{not json")
    with pytest.raises(DataError, match="meta: not valid JSON"):
        load_dataset(_write(tmp_path / "a.npz", arrays))
    arrays["meta"] = np.asarray(json.dumps([1, 2]))
    with pytest.raises(DataError, match="meta: must be a JSON object"):
        load_dataset(_write(tmp_path / "b.npz", arrays))


def test_missing_and_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="no such dataset file"):
        load_dataset(tmp_path / "absent.npz")
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"this is not a zip archive")
    with pytest.raises(DataError, match=r"is not a readable dataset .*regenerate it with `tmw dataset synth"):
        load_dataset(garbage)
    # Text is no archive, and no pickle to load unsafely either, as numpy alone would suggest.
    with pytest.raises(DataError, match=r"not an \.npz archive: it begins b'this'\)") as refused:
        load_dataset(garbage)
    assert "pickle" not in str(refused.value)
    empty = tmp_path / "empty.npz"
    empty.touch()
    with pytest.raises(DataError, match=r"empty\.npz is not a readable dataset \(an empty file\)"):
        load_dataset(empty)


def flip_byte_in_member(path: Path, member: str, at: int = 0) -> Path:
    """Invert one byte of ``member``'s compressed data inside the archive (the CRC is left as it was)."""
    with zipfile.ZipFile(path) as archive:
        info = archive.getinfo(member)
    data = bytearray(path.read_bytes())
    # The member's data follows its 30-byte local header, its name and its local extra field.
    name_length = int.from_bytes(data[info.header_offset + 26 : info.header_offset + 28], "little")
    extra_length = int.from_bytes(data[info.header_offset + 28 : info.header_offset + 30], "little")
    data[info.header_offset + 30 + name_length + extra_length + at] ^= 0xFF
    path.write_bytes(bytes(data))
    return path


def test_a_corrupt_deflate_stream_is_a_data_error(tmp_path: Path, small_dataset: TactileDataset) -> None:
    # The first byte of a deflate stream holds its block header: inverted, zlib refuses the stream.
    path = flip_byte_in_member(save_dataset(small_dataset, tmp_path / "set.npz"), "taps.npy")
    with pytest.raises(DataError, match=r"set\.npz is not a readable dataset \(Error -3 while decompressing"):
        load_dataset(path)


def test_any_flipped_byte_loads_or_is_a_data_error(tmp_path: Path, small_dataset: TactileDataset) -> None:
    good = save_dataset(small_dataset, tmp_path / "good.npz").read_bytes()
    damaged = tmp_path / "damaged.npz"
    for offset in range(len(good)):
        data = bytearray(good)
        data[offset] ^= 0xFF
        damaged.write_bytes(bytes(data))
        try:
            load_dataset(damaged)
        except DataError:
            continue


def test_class_geometry(small_dataset: TactileDataset) -> None:
    # offsets 0, .5, 1, 1.5, 2, 2.5 in classes of two taps
    np.testing.assert_allclose(small_dataset.position_centres_mm, [0.25, 1.25, 2.25])
    assert small_dataset.position_width_mm == pytest.approx(1.0)
    assert small_dataset.edge_offset_mm == pytest.approx(1.25)
    assert small_dataset.nearest_position_index(1.4) == 1
    assert small_dataset.nearest_position_index(-5.0) == 0
    assert small_dataset.nearest_position_index(99.0) == 2
    # angles 0, 90, 180, 270: 350 degrees is nearest to 0 on the circle
    assert small_dataset.nearest_angle_index(350.0) == 0
    assert small_dataset.nearest_angle_index(200.0) == 2
    np.testing.assert_array_equal(small_dataset.class_taps(1, 2), small_dataset.taps[1, 4:6])


def test_edge_offset_from_meta() -> None:
    dataset = random_dataset()
    tagged = TactileDataset(
        dataset.taps, dataset.angles_deg, dataset.offsets_mm, 2, 50.0, meta={"edge_offset_mm": 2.0}
    )
    assert tagged.edge_offset_mm == 2.0


def test_a_saved_dataset_is_readable_by_others_under_a_usual_umask(
    tmp_path: Path, small_dataset: TactileDataset
) -> None:
    previous = os.umask(0o022)
    try:
        path = save_dataset(small_dataset, tmp_path / "set.npz")
    finally:
        os.umask(previous)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644
