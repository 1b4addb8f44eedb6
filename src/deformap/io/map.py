"""The map file format: one ``.npz`` archive per map (numpy's zip of ``.npy`` arrays).

Arrays: ``poses`` (N,3) float64, ``odometry`` (N-1,3) float64, ``odometry_cov`` (N-1,3,3) float64,
``descriptors`` (N,D) float32, and optionally ``ground_truth`` (N,3) float64, ``timestamps`` (N,)
float64, ``image_names`` (N,) unicode. Scalars: ``format`` ("deformap-map"), ``version`` (1),
``name`` (unicode), ``metadata`` (a JSON string). No pickles: files load with
``allow_pickle=False``. Writing is atomic and byte-deterministic; reading checks every field and names the bad one.
"""

from __future__ import annotations

import json
import os
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from deformap.errors import MapFileError, MapValidationError
from deformap.io.archive import check_archive_path, write_npz
from deformap.maps import Map

FORMAT_NAME = "deformap-map"
FORMAT_VERSION = 1
_REQUIRED = ("format", "version", "name", "poses", "odometry", "odometry_cov", "descriptors")
_OPTIONAL = ("ground_truth", "timestamps", "image_names", "metadata")


def write_map(path: str | os.PathLike[str], m: Map, compress: bool = False) -> Path:
    """Write ``m`` to ``path`` (``.npz``) atomically; returns the path written.

    ``compress`` deflates the members (fast level 1; sparse descriptors shrink 2-3x); the file reads
    the same either way.
    """
    target = Path(path)
    arrays: dict[str, Any] = {
        "format": np.array(FORMAT_NAME),
        "version": np.array(FORMAT_VERSION),
        "name": np.array(m.name),
        "poses": m.poses,
        "odometry": m.odometry,
        "odometry_cov": m.odometry_cov,
        "descriptors": m.descriptors,
        "metadata": np.array(json.dumps(m.metadata, sort_keys=True)),
    }
    if m.ground_truth is not None:
        arrays["ground_truth"] = m.ground_truth
    if m.timestamps is not None:
        arrays["timestamps"] = m.timestamps
    if m.image_names is not None:
        arrays["image_names"] = np.array(m.image_names, dtype=np.str_)
    # the same map always gives the same bytes (io.archive): a rebuilt benchmark is byte-identical
    return write_npz(target, arrays, compress)


def read_map(path: str | os.PathLike[str]) -> Map:
    """Read a map file written by :func:`write_map`.

    Raises:
        MapFileError: the file is missing, truncated or corrupt, or a field is absent or invalid;
            the message names the file and the field.
    """
    p = str(path)
    check_archive_path(p, MapFileError, "map")
    try:
        with np.load(p, allow_pickle=False) as archive:
            keys = set(archive.files)
            if "format" in keys and str(_read(archive, p, "format")) != FORMAT_NAME:
                # another deformap file (a descriptor file, say): say what it is, not which key it lacks
                raise MapFileError(p, "format", f"expected {FORMAT_NAME!r}, got {str(archive['format'])!r}")
            for key in _REQUIRED:
                if key not in keys:
                    raise MapFileError(p, key, "missing from the file")
            fields = {key: _read(archive, p, key) for key in (*_REQUIRED, *_OPTIONAL) if key in keys}
    except MapFileError:
        raise
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError, NotImplementedError, zlib.error) as exc:
        raise MapFileError(p, "<file>", f"not a readable map archive ({type(exc).__name__}: {exc})") from None
    if str(fields["format"]) != FORMAT_NAME:
        raise MapFileError(p, "format", f"expected {FORMAT_NAME!r}, got {str(fields['format'])!r}")
    version = fields["version"]
    if version.shape != () or version.dtype.kind not in "iu" or int(version) != FORMAT_VERSION:
        raise MapFileError(p, "version", f"unsupported version {version!r} (this deformap reads {FORMAT_VERSION})")
    metadata: dict[str, Any] = {}
    if "metadata" in fields:
        try:
            metadata = json.loads(str(fields["metadata"]))
        except json.JSONDecodeError as exc:
            raise MapFileError(p, "metadata", f"not valid JSON ({exc})") from None
        if not isinstance(metadata, dict):
            raise MapFileError(p, "metadata", "must be a JSON object")
    names = fields.get("image_names")
    try:
        return Map(
            name=str(fields["name"]),
            poses=fields["poses"],
            odometry=fields["odometry"],
            odometry_cov=fields["odometry_cov"],
            descriptors=fields["descriptors"],
            ground_truth=fields.get("ground_truth"),
            timestamps=fields.get("timestamps"),
            image_names=None if names is None else tuple(str(n) for n in np.atleast_1d(names)),
            metadata=metadata,
        )
    except MapValidationError as exc:
        raise MapFileError(p, exc.field, exc.problem) from None


def _read(archive: Any, path: str, key: str) -> np.ndarray:
    try:
        value = archive[key]
    except Exception as exc:  # zip CRC errors, truncated members, pickled objects
        raise MapFileError(path, key, f"cannot be read ({type(exc).__name__}: {exc})") from None
    if not isinstance(value, np.ndarray):  # a member that is not a .npy array (raw bytes)
        raise MapFileError(path, key, "not a numpy array member")
    return value
