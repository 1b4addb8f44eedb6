"""The descriptor cache: round trip, keys, unreadable entries."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from deformap.features.cache import DescriptorCache

H = "ab" * 32


def test_round_trip_and_keys(tmp_path: Path) -> None:
    cache = DescriptorCache(tmp_path / "c")
    value = np.arange(5, dtype=np.float32)
    assert cache.get(H, "m1", "fc6") is None
    cache.put(H, "m1", "fc6", value)
    np.testing.assert_array_equal(cache.get(H, "m1", "fc6"), value)
    assert cache.get(H, "m2", "fc6") is None  # another model
    assert cache.get(H, "m1", "fc7") is None  # another layer
    assert cache.get("cd" * 32, "m1", "fc6") is None  # another image
    assert cache.entry_path(H, "m1", "fc6") == tmp_path / "c" / "m1" / "fc6" / "ab" / f"{H}.npy"
    assert not list((tmp_path / "c").rglob("*.tmp"))  # atomic writes leave no temporary file


def test_unreadable_entry_is_a_miss_and_is_rewritten(tmp_path: Path) -> None:
    cache = DescriptorCache(tmp_path)
    path = cache.entry_path(H, "m", "l")
    path.parent.mkdir(parents=True)
    path.write_bytes(b"\x93NUMPY truncated")
    assert cache.get(H, "m", "l") is None
    cache.put(H, "m", "l", np.ones(3, dtype=np.float32))
    assert cache.get(H, "m", "l") is not None


def test_unsafe_names_stay_inside_the_root(tmp_path: Path) -> None:
    cache = DescriptorCache(tmp_path)
    path = cache.entry_path(H, "../../evil", "a/b")
    assert tmp_path in path.parents and ".." not in path.parts
    with pytest.raises(ValueError):
        cache.entry_path("../x", "m", "l")
