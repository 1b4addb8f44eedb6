"""The map type: validation names the field and the offending index."""

from __future__ import annotations

import numpy as np
import pytest

from deformap.geometry import se2
from deformap.errors import MapValidationError
from deformap.maps import Map
from deformap.odometry import OdometryNoise
from deformap.testing.maps import straight_road_map


def _arrays(n: int = 4, d: int = 3) -> dict:
    return {
        "name": "m",
        "poses": np.zeros((n, 3)),
        "odometry": np.tile([1.0, 0.0, 0.0], (n - 1, 1)),
        "odometry_cov": np.tile(np.eye(3) * 0.01, (n - 1, 1, 1)),
        "descriptors": np.ones((n, d), dtype=np.float32),
    }


def test_valid_map_is_read_only() -> None:
    m = Map(**_arrays())
    assert len(m) == 4 and m.descriptor_dim == 3
    with pytest.raises(ValueError):
        m.poses[0, 0] = 1.0


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("poses", np.zeros((4, 2)), r"expected shape \(N, 3\)"),
        ("odometry", np.zeros((4, 3)), r"expected shape \(3, 3\)"),
        ("descriptors", np.ones((5, 3), dtype=np.float32), "5 descriptors for 4 poses"),
        ("timestamps", np.array([0.0, 1.0, 1.0, 2.0]), "not strictly increasing at index 2"),
        ("ground_truth", np.zeros((3, 3)), r"expected shape \(4, 3\)"),
        ("image_names", ("a", "b"), "2 names for 4 poses"),
        ("name", "", "non-empty"),
    ],
)
def test_validation_names_field(field: str, value: object, message: str) -> None:
    kwargs = _arrays()
    kwargs[field] = value
    with pytest.raises(MapValidationError, match=message) as info:
        Map(**kwargs)
    assert info.value.field == field


def test_nan_reports_index() -> None:
    kwargs = _arrays()
    poses = np.zeros((4, 3))
    poses[2, 1] = np.nan
    kwargs["poses"] = poses
    with pytest.raises(MapValidationError, match="index 2"):
        Map(**kwargs)


def test_covariance_must_be_positive_definite() -> None:
    kwargs = _arrays()
    cov = np.tile(np.eye(3) * 0.01, (3, 1, 1))
    cov[1, 2, 2] = 0.0
    kwargs["odometry_cov"] = cov
    with pytest.raises(MapValidationError, match="positive definite at index 1"):
        Map(**kwargs)


def test_empty_map_rejected() -> None:
    with pytest.raises(MapValidationError, match="at least one pose"):
        Map("m", np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 2), np.float32))


def test_from_odometry_dead_reckons() -> None:
    m = Map.from_odometry("m", [[1, 0, np.pi / 2], [1, 0, 0]], np.tile(np.eye(3), (2, 1, 1)), np.ones((3, 2)))
    # 1 m along x, turn left 90°, then 1 m along the new heading (+y).
    np.testing.assert_allclose(m.poses, [[0, 0, 0], [1, 0, np.pi / 2], [1, 1, np.pi / 2]], atol=1e-12)


def test_slice_is_the_dead_reckoning_of_its_own_odometry() -> None:
    m = straight_road_map(length=40, noise=OdometryNoise(), seed=3)
    piece = m.slice(10, 30)
    assert len(piece) == 20
    np.testing.assert_allclose(piece.poses[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(piece.poses, se2.integrate(piece.odometry), atol=1e-9)
    np.testing.assert_array_equal(piece.ground_truth, m.ground_truth[10:30])
    assert piece.metadata["start"] == 10


def test_drift_is_zero_for_exact_odometry_and_positive_with_noise() -> None:
    assert straight_road_map(length=100).drift_m() == pytest.approx(0.0, abs=1e-9)
    assert straight_road_map(length=100, noise=OdometryNoise(), seed=1).drift_m() > 0.0
    assert straight_road_map(length=100).length_m() == pytest.approx(99.0)
