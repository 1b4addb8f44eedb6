"""The descriptor file: round trip and errors naming the field."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from deformap.errors import DescriptorFileError
from deformap.io.descriptors import DescriptorSet, read_descriptors, write_descriptors


def test_round_trip(tmp_path: Path) -> None:
    ds = DescriptorSet(np.arange(6, dtype=np.float32).reshape(3, 2), ("a", "b", "c"), {"layer": "fc6"},
                       ({"name": "z", "reason": "broken"},))
    back = read_descriptors(write_descriptors(tmp_path / "d.npz", ds))
    np.testing.assert_array_equal(back.descriptors, ds.descriptors)
    assert back.image_names == ("a", "b", "c") and back.extractor == {"layer": "fc6"}
    assert back.skipped == ({"name": "z", "reason": "broken"},) and len(back) == 3


def test_errors_name_file_and_field(tmp_path: Path) -> None:
    with pytest.raises(DescriptorFileError, match="no such file"):
        read_descriptors(tmp_path / "none.npz")
    (tmp_path / "bad.npz").write_bytes(b"nonsense")
    with pytest.raises(DescriptorFileError, match="bad.npz"):
        read_descriptors(tmp_path / "bad.npz")
    np.savez(tmp_path / "partial.npz", descriptors=np.zeros((1, 2), np.float32))
    with pytest.raises(DescriptorFileError, match="'format'"):
        read_descriptors(tmp_path / "partial.npz")


def test_same_descriptors_same_bytes_and_own_error_family(tmp_path: Path) -> None:
    from deformap.errors import InputError, MapFileError

    ds = DescriptorSet(np.ones((2, 3), dtype=np.float32), ("x.png", "y.png"), {"kind": "patchnorm"})
    write_descriptors(tmp_path / "a.npz", ds)
    write_descriptors(tmp_path / "b.npz", ds)
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    assert issubclass(DescriptorFileError, InputError) and not issubclass(DescriptorFileError, MapFileError)
    np.savez(tmp_path / "nan.npz", format=np.array("deformap-descriptors"), version=np.array(1),
             descriptors=np.array([[1.0, np.nan]], np.float32), image_names=np.array(["a"]),
             extractor=np.array("{}"), skipped=np.array("[]"))
    with pytest.raises(DescriptorFileError, match=r"'descriptors': non-finite value .* row 0"):
        read_descriptors(tmp_path / "nan.npz")
