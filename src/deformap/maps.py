"""The map type: one robot session as a sequence of poses with odometry and image descriptors.

Frames: ``poses`` are estimates in the map's own frame (dead-reckoned, so they drift);
``ground_truth`` (optional, for evaluation only) is in a world frame shared by maps of the same
place; ``odometry[i]`` is the measured motion from pose ``i`` to pose ``i+1`` expressed in the
frame of pose ``i`` (metres, radians), with covariance ``odometry_cov[i]`` ordered (x, y, theta).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from deformap.geometry import se2
from deformap.errors import MapValidationError


def _first_bad_index(mask: NDArray[np.bool_]) -> int:
    return int(np.flatnonzero(mask.reshape(mask.shape[0], -1).any(axis=1))[0])


def _check_array(name: str, value: Any, shape: tuple[int | None, ...], dtype: type) -> NDArray[Any]:
    try:
        arr = np.array(value, dtype=dtype, copy=True)
    except (TypeError, ValueError) as exc:
        raise MapValidationError(name, f"cannot be read as {np.dtype(dtype).name} numbers ({exc})") from None
    if arr.ndim != len(shape) or any(want is not None and got != want for got, want in zip(arr.shape, shape)):
        want = "(" + ", ".join("N" if w is None else str(w) for w in shape) + ")"
        raise MapValidationError(name, f"expected shape {want}, got {arr.shape}")
    if arr.size and not np.isfinite(arr).all():
        raise MapValidationError(name, f"non-finite value (NaN or inf) at index {_first_bad_index(~np.isfinite(arr))}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Map:
    """One session's map. Arrays are validated on construction and made read-only.

    Attributes:
        name: the map's name (e.g. the session "01").
        poses: (N, 3) pose estimates (x m, y m, theta rad) in the map's own frame.
        odometry: (N-1, 3) measured relative motion from pose i to i+1, in the frame of pose i.
        odometry_cov: (N-1, 3, 3) covariance of each odometry measurement (m², rad²).
        descriptors: (N, D) float32 global image descriptor per pose.
        ground_truth: optional (N, 3) true poses in the world frame (evaluation only).
        timestamps: optional (N,) strictly increasing times in seconds.
        image_names: optional N image file names, in pose order.
        metadata: free JSON-ready facts about the map (session, season, source).
    """

    name: str
    poses: NDArray[np.float64]
    odometry: NDArray[np.float64]
    odometry_cov: NDArray[np.float64]
    descriptors: NDArray[np.float32]
    ground_truth: NDArray[np.float64] | None = None
    timestamps: NDArray[np.float64] | None = None
    image_names: tuple[str, ...] | None = None
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise MapValidationError("name", f"must be a non-empty string, got {self.name!r}")
        poses = _check_array("poses", self.poses, (None, 3), np.float64)
        n = poses.shape[0]
        if n == 0:
            raise MapValidationError("poses", "a map needs at least one pose, got 0")
        steps = max(n - 1, 0)
        odometry = _check_array("odometry", self.odometry, (steps, 3), np.float64)
        cov = _check_array("odometry_cov", self.odometry_cov, (steps, 3, 3), np.float64)
        if steps:
            asym = np.abs(cov - np.swapaxes(cov, 1, 2)) > 1e-9 * (1.0 + np.abs(cov))
            if asym.any():
                raise MapValidationError("odometry_cov", f"not symmetric at index {_first_bad_index(asym)}")
            eig = np.linalg.eigvalsh(cov)
            bad = eig <= 0
            if bad.any():
                raise MapValidationError(
                    "odometry_cov", f"not positive definite at index {_first_bad_index(bad)}"
                )
        descriptors = _check_array("descriptors", self.descriptors, (None, None), np.float32)
        if descriptors.shape[0] != n:
            raise MapValidationError(
                "descriptors", f"{descriptors.shape[0]} descriptors for {n} poses (one per pose expected)"
            )
        if descriptors.shape[1] == 0:
            raise MapValidationError("descriptors", "descriptor dimension is 0")
        object.__setattr__(self, "poses", poses)
        object.__setattr__(self, "odometry", odometry)
        object.__setattr__(self, "odometry_cov", cov)
        object.__setattr__(self, "descriptors", descriptors)
        if self.ground_truth is not None:
            object.__setattr__(self, "ground_truth", _check_array("ground_truth", self.ground_truth, (n, 3), np.float64))
        if self.timestamps is not None:
            ts = _check_array("timestamps", self.timestamps, (n,), np.float64)
            bad = np.diff(ts) <= 0
            if bad.any():
                i = int(np.flatnonzero(bad)[0]) + 1
                raise MapValidationError(
                    "timestamps", f"not strictly increasing at index {i} ({float(ts[i - 1])!r} then {float(ts[i])!r})"
                )
            object.__setattr__(self, "timestamps", ts)
        if self.image_names is not None:
            names = tuple(self.image_names)
            if len(names) != n:
                raise MapValidationError("image_names", f"{len(names)} names for {n} poses")
            for i, nm in enumerate(names):
                if not isinstance(nm, str):
                    raise MapValidationError("image_names", f"entry at index {i} is not a string: {nm!r}")
            object.__setattr__(self, "image_names", names)
        if not isinstance(self.metadata, dict):
            raise MapValidationError("metadata", f"must be a dict, got {type(self.metadata).__name__}")

    # -- construction -------------------------------------------------------------------------

    @classmethod
    def from_odometry(
        cls,
        name: str,
        odometry: ArrayLike,
        odometry_cov: ArrayLike,
        descriptors: ArrayLike,
        **optional: Any,
    ) -> Map:
        """A map whose pose estimates are the dead reckoning of its odometry from the origin."""
        odo = np.asarray(odometry, dtype=np.float64).reshape(-1, 3)
        return cls(name=name, poses=se2.integrate(odo), odometry=odo, odometry_cov=odometry_cov,
                   descriptors=descriptors, **optional)

    # -- views --------------------------------------------------------------------------------

    def __len__(self) -> int:
        return int(self.poses.shape[0])

    @property
    def descriptor_dim(self) -> int:
        """Dimension D of the image descriptors."""
        return int(self.descriptors.shape[1])

    def length_m(self) -> float:
        """Route length in metres (ground truth where known, else the estimate)."""
        track = self.ground_truth if self.ground_truth is not None else self.poses
        return float(se2.travel_distance(track)[-1])

    def drift_m(self) -> float | None:
        """End-point drift in metres: distance between the last estimated and last true pose,
        after aligning the first estimated pose onto the first true one. None without ground truth."""
        if self.ground_truth is None:
            return None
        align = se2.rigid_alignment(self.poses[0], self.ground_truth[0])
        end = se2.compose(align, self.poses[-1])
        return float(np.linalg.norm(end[:2] - self.ground_truth[-1, :2]))

    def slice(self, start: int, stop: int, name: str | None = None) -> Map:
        """The sub-map of poses ``start..stop-1``, with its estimates re-expressed from its own first pose.

        The estimate of the piece is the piece of the estimate moved so its first pose is the origin,
        which is exactly the dead reckoning of the piece's own odometry.
        """
        if not (0 <= start < stop <= len(self)):
            raise MapValidationError("slice", f"invalid range [{start}, {stop}) for a map of {len(self)} poses")
        origin = se2.inverse(self.poses[start])
        poses = se2.compose(origin, self.poses[start:stop])
        return dataclasses.replace(
            self,
            name=name or f"{self.name}[{start}:{stop}]",
            poses=poses,
            odometry=self.odometry[start : stop - 1],
            odometry_cov=self.odometry_cov[start : stop - 1],
            descriptors=self.descriptors[start:stop],
            ground_truth=None if self.ground_truth is None else self.ground_truth[start:stop],
            timestamps=None if self.timestamps is None else self.timestamps[start:stop],
            image_names=None if self.image_names is None else self.image_names[start:stop],
            metadata={**self.metadata, "parent": self.name, "start": start, "stop": stop},
        )

    def replace(self, **changes: Any) -> Map:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


def same_session(a: Map, b: Map) -> bool:
    """Whether two maps are one session (the same object, or equal poses, odometry and
    descriptors): matching such a pair is a search for the session's own revisits."""
    if a is b:
        return True
    return (len(a) == len(b) and np.array_equal(a.poses, b.poses) and np.array_equal(a.odometry, b.odometry)
            and np.array_equal(a.descriptors, b.descriptors))
