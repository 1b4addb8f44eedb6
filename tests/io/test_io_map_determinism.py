"""Map files are byte-deterministic (a rebuilt benchmark is identical) and may be compressed."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from deformap.io.map import read_map, write_map
from deformap.testing.maps import straight_road_map


def test_same_map_same_bytes_and_compressed_roundtrip(tmp_path: Path) -> None:
    m = straight_road_map(length=30, seed=1)
    write_map(tmp_path / "a.npz", m)
    write_map(tmp_path / "b.npz", m)
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    sparse = m.replace(descriptors=np.zeros((30, 512), dtype=np.float32))
    write_map(tmp_path / "plain.npz", sparse)
    write_map(tmp_path / "small.npz", sparse, compress=True)
    assert (tmp_path / "small.npz").stat().st_size < (tmp_path / "plain.npz").stat().st_size / 5
    back = read_map(tmp_path / "small.npz")
    np.testing.assert_array_equal(back.descriptors, sparse.descriptors)
    np.testing.assert_array_equal(back.poses, m.poses)
