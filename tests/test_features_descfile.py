"""The descriptor file: round trip and errors naming the field."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from deformap.errors import MapFileError
from deformap.features.descfile import DescriptorSet, load_descriptors, save_descriptors


def test_round_trip(tmp_path: Path) -> None:
    ds = DescriptorSet(np.arange(6, dtype=np.float32).reshape(3, 2), ("a", "b", "c"), {"layer": "fc6"},
                       ({"name": "z", "reason": "broken"},))
    back = load_descriptors(save_descriptors(tmp_path / "d.npz", ds))
    np.testing.assert_array_equal(back.descriptors, ds.descriptors)
    assert back.image_names == ("a", "b", "c") and back.extractor == {"layer": "fc6"}
    assert back.skipped == ({"name": "z", "reason": "broken"},) and len(back) == 3


def test_errors_name_file_and_field(tmp_path: Path) -> None:
    with pytest.raises(MapFileError, match="no such file"):
        load_descriptors(tmp_path / "none.npz")
    (tmp_path / "bad.npz").write_bytes(b"nonsense")
    with pytest.raises(MapFileError, match="bad.npz"):
        load_descriptors(tmp_path / "bad.npz")
    np.savez(tmp_path / "partial.npz", descriptors=np.zeros((1, 2), np.float32))
    with pytest.raises(MapFileError, match="'format'"):
        load_descriptors(tmp_path / "partial.npz")
