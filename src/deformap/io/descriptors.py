"""The descriptor file format: image descriptors without poses (a ``.npz`` archive).

``deformap features`` writes one when no map is given (a map needs poses and odometry, which images
alone do not have). Arrays: ``descriptors`` (N, D) float32, ``image_names`` (N,) unicode. Scalars:
``format`` ("deformap-descriptors"), ``version`` (1), ``extractor`` (a JSON object: the model and
layer record), ``skipped`` (a JSON list of ``{"name", "reason"}`` for images left out with
``--skip-bad``). No pickles; writing is atomic and byte-deterministic; reading names the file and the bad field.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from deformap.errors import DescriptorFileError
from deformap.io.archive import check_archive_path, write_npz

FORMAT_NAME = "deformap-descriptors"
FORMAT_VERSION = 1


@dataclass(frozen=True, eq=False)
class DescriptorSet:
    """Descriptors of N images, in order, with what made them.

    Attributes:
        descriptors: (N, D) float32, row i describes ``image_names[i]``.
        image_names: the N image names (as listed: folder-relative or as written in a list file).
        extractor: JSON-ready record of the descriptor (kind, model id, layer, ...).
        skipped: images left out, each ``{"name", "reason"}``.
    """

    descriptors: NDArray[np.float32]
    image_names: tuple[str, ...]
    extractor: dict[str, Any] = field(default_factory=dict)
    skipped: tuple[dict[str, str], ...] = ()

    def __len__(self) -> int:
        return int(self.descriptors.shape[0])


def write_descriptors(path: str | os.PathLike[str], ds: DescriptorSet) -> Path:
    """Write ``ds`` to ``path`` atomically and byte-deterministically; returns the path."""
    return write_npz(Path(path), {
        "format": np.array(FORMAT_NAME),
        "version": np.array(FORMAT_VERSION),
        "descriptors": np.asarray(ds.descriptors, dtype=np.float32),
        "image_names": np.array(ds.image_names, dtype=np.str_).reshape(-1),
        "extractor": np.array(json.dumps(ds.extractor, sort_keys=True)),
        "skipped": np.array(json.dumps(list(ds.skipped), sort_keys=True)),
    })


def read_descriptors(path: str | os.PathLike[str]) -> DescriptorSet:
    """Read a descriptor file written by :func:`write_descriptors`.

    Raises:
        DescriptorFileError: missing or corrupt file, or a missing/invalid field (named in the message).
    """
    p = str(path)
    check_archive_path(p, DescriptorFileError, "descriptor")
    try:
        with np.load(p, allow_pickle=False) as archive:
            for key in ("format", "version", "descriptors", "image_names", "extractor", "skipped"):
                if key not in archive.files:
                    raise DescriptorFileError(p, key, "missing from the file")
            fields = {key: archive[key] for key in archive.files}
            for key, value in fields.items():
                if not isinstance(value, np.ndarray):  # a member that is not a .npy array (raw bytes)
                    raise DescriptorFileError(p, key, "not a numpy array member")
    except DescriptorFileError:
        raise
    except Exception as exc:  # zip CRC errors, truncated or pickled members: the file is corrupt
        raise DescriptorFileError(p, "<file>", f"not a readable descriptor archive ({type(exc).__name__}: {exc})") from None
    if str(fields["format"]) != FORMAT_NAME:
        raise DescriptorFileError(p, "format", f"expected {FORMAT_NAME!r}, got {str(fields['format'])!r}")
    if fields["version"].shape != () or fields["version"].dtype.kind not in "iu" or int(fields["version"]) != FORMAT_VERSION:
        raise DescriptorFileError(p, "version", f"unsupported version {fields['version']!r}")
    desc = fields["descriptors"]
    if desc.ndim != 2 or desc.dtype != np.float32:
        raise DescriptorFileError(p, "descriptors", f"expected (N, D) float32, got {desc.shape} {desc.dtype}")
    names = tuple(str(n) for n in np.atleast_1d(fields["image_names"]))
    if len(names) != desc.shape[0]:
        raise DescriptorFileError(p, "image_names", f"{len(names)} names for {desc.shape[0]} descriptors")
    if desc.size and not np.isfinite(desc).all():
        row = int(np.flatnonzero(~np.isfinite(desc).all(axis=1))[0])
        raise DescriptorFileError(p, "descriptors", f"non-finite value (NaN or inf) in row {row}")
    parsed = {}
    for key in ("extractor", "skipped"):
        try:
            parsed[key] = json.loads(str(fields[key]))
        except json.JSONDecodeError as exc:
            raise DescriptorFileError(p, key, f"not valid JSON ({exc})") from None
    if not isinstance(parsed["extractor"], dict):
        raise DescriptorFileError(p, "extractor", "must be a JSON object")
    if not isinstance(parsed["skipped"], list):
        raise DescriptorFileError(p, "skipped", "must be a JSON list")
    return DescriptorSet(desc, names, parsed["extractor"], tuple(parsed["skipped"]))
