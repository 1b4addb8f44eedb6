"""Content fingerprints of maps: which maps a result was made from.

A match file records, for its query and reference, the map's name, pose count and a SHA-256 of its
content (:func:`map_fingerprint`); ``evaluate`` refuses maps whose fingerprint differs
(:func:`check_recorded_map`), and the benchmark's resume keeps a task result only while its input
maps hash the same. The hash covers the arrays that matching and evaluation read (poses, odometry
and its covariance, descriptors, ground truth), each with its dtype and shape, so two files that
store the same map (compressed or not) have the same fingerprint.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np

from deformap.errors import InputError
from deformap.maps import Map

_HASHED = ("poses", "odometry", "odometry_cov", "descriptors", "ground_truth")


def map_content_hash(m: Map) -> str:
    """Hex SHA-256 of the map's arrays (see the module docstring)."""
    h = hashlib.sha256()
    for name in _HASHED:
        value = getattr(m, name)
        if value is None:
            h.update(f"{name}:none;".encode())
            continue
        a = np.ascontiguousarray(value)
        h.update(f"{name}:{a.dtype.str}:{a.shape};".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def map_fingerprint(m: Map) -> dict[str, Any]:
    """``{"name", "poses", "sha256"}`` of a map, as a match file records it."""
    return {"name": m.name, "poses": len(m), "sha256": map_content_hash(m)}


def check_recorded_map(record: Any, m: Map, role: str, map_path: Any, result_path: Any) -> bool:
    """Raise :class:`InputError` unless map ``m`` (read from ``map_path``) is the ``role`` map
    (``"query"``/``"reference"``) recorded in the result file ``result_path``.

    Returns False when the record has no content hash to compare (a file written before hashes
    were recorded): the pose count is still checked; the caller says the maps were not verified.
    """
    if not isinstance(record, dict):
        return False
    poses = record.get("poses")
    if isinstance(poses, int) and poses != len(m):
        raise InputError(f"{result_path}: field '{role}.poses': the match was made from a {role} map of {poses} poses, "
                         f"but {map_path} has {len(m)}")
    digest = record.get("sha256")
    if not isinstance(digest, str):
        return False
    if digest != map_content_hash(m):
        name = record.get("name")
        raise InputError(f"{result_path}: field '{role}.sha256': the match was made from another {role} map "
                         f"('{name}', {poses} poses) than {map_path} ('{m.name}'): its content differs")
    return True
