"""The map file format: exact round trip, atomic writes, clear errors on bad files."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from deformap.errors import MapFileError
from deformap.io.map import read_map, write_map
from deformap.odometry import OdometryNoise
from deformap.testing.maps import straight_road_map


def test_round_trip_is_exact(tmp_path: Path) -> None:
    m = straight_road_map(length=30, noise=OdometryNoise(), seed=2).replace(
        image_names=tuple(f"img_{i:03d}.png" for i in range(30)), metadata={"season": 1}
    )
    path = write_map(tmp_path / "m.npz", m)
    back = read_map(path)
    for field in ("poses", "odometry", "odometry_cov", "descriptors", "ground_truth", "timestamps"):
        np.testing.assert_array_equal(getattr(back, field), getattr(m, field))
        assert getattr(back, field).dtype == getattr(m, field).dtype
    assert back.image_names == m.image_names and back.metadata == {"season": 1} and back.name == m.name


def test_write_leaves_no_temporary_file(tmp_path: Path) -> None:
    write_map(tmp_path / "m.npz", straight_road_map(length=5))
    assert [p.name for p in tmp_path.iterdir()] == ["m.npz"]


def test_truncated_file(tmp_path: Path) -> None:
    path = write_map(tmp_path / "m.npz", straight_road_map(length=20))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(MapFileError, match=str(path)) as info:
        read_map(path)
    assert info.value.field == "<file>" or info.value.field in {"poses", "descriptors"}


def test_not_an_archive(tmp_path: Path) -> None:
    path = tmp_path / "m.npz"
    path.write_text("hello")
    with pytest.raises(MapFileError, match="not a readable map archive"):
        read_map(path)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(MapFileError, match="no such file"):
        read_map(tmp_path / "absent.npz")


def _rewrite(path: Path, **changes: object) -> None:
    with np.load(path) as archive:
        arrays = {k: archive[k] for k in archive.files}
    arrays.update(changes)
    for key in [k for k, v in changes.items() if v is None]:
        arrays.pop(key)
    np.savez(path, **arrays)


def test_missing_field_is_named(tmp_path: Path) -> None:
    path = write_map(tmp_path / "m.npz", straight_road_map(length=10))
    _rewrite(path, descriptors=None)
    with pytest.raises(MapFileError, match="field 'descriptors': missing"):
        read_map(path)


def test_wrong_field_is_named(tmp_path: Path) -> None:
    path = write_map(tmp_path / "m.npz", straight_road_map(length=10))
    _rewrite(path, odometry=np.zeros((4, 3)))
    with pytest.raises(MapFileError, match=r"field 'odometry': expected shape \(9, 3\)"):
        read_map(path)


def test_bad_metadata_and_version(tmp_path: Path) -> None:
    path = write_map(tmp_path / "m.npz", straight_road_map(length=10))
    _rewrite(path, metadata=np.array("{not json"))
    with pytest.raises(MapFileError, match="field 'metadata'"):
        read_map(path)
    _rewrite(path, metadata=np.array(json.dumps({})), version=np.array(99))
    with pytest.raises(MapFileError, match="field 'version'"):
        read_map(path)


def test_corrupt_member(tmp_path: Path) -> None:
    path = write_map(tmp_path / "m.npz", straight_road_map(length=200, descriptor_dim=64))
    raw = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as z:
        info = z.getinfo("descriptors.npy")
    middle = info.header_offset + 100 + info.compress_size // 2
    raw[middle : middle + 16] = b"\xff" * 16
    path.write_bytes(bytes(raw))
    with pytest.raises(MapFileError, match="descriptors"):
        read_map(path)


def test_written_file_has_ordinary_permissions(tmp_path: Path) -> None:
    import os
    import stat

    mask = os.umask(0o022)
    try:
        path = write_map(tmp_path / "m.npz", straight_road_map(length=5))
    finally:
        os.umask(mask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644


def test_files_that_are_not_map_archives_say_what_they_are(tmp_path: Path) -> None:
    text = tmp_path / "notes.npz"
    text.write_text("hello")
    with pytest.raises(MapFileError, match="not a zip file") as info:
        read_map(text)
    assert "pickle" not in str(info.value)  # numpy's words for any non-zip file, misleading here
    array = tmp_path / "poses.npy"
    np.save(array, np.zeros((3, 3)))
    with pytest.raises(MapFileError, match="not a zip file"):
        read_map(array)
    with pytest.raises(MapFileError, match="is a folder"):
        read_map(tmp_path)


def test_another_deformap_file_is_named_by_its_format(tmp_path: Path) -> None:
    other = tmp_path / "desc.npz"
    np.savez(other, format=np.array("deformap-descriptors"), descriptors=np.zeros((2, 4), np.float32))
    with pytest.raises(MapFileError, match="field 'format': expected 'deformap-map', got 'deformap-descriptors'"):
        read_map(other)
