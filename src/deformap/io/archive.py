"""The byte-deterministic, atomic ``.npz`` writer shared by the archive formats (map, descriptors),
and the checks both readers make before opening one.

``np.savez`` stamps each member with the current time, so the same content written twice gives
different bytes; here every member carries a fixed time stamp and fixed permissions, so the same
arrays always give the same file (a rebuilt benchmark is byte-identical). The file is written
through :func:`deformap.atomic.atomic_open`: a reader never sees half of it.
"""

from __future__ import annotations

import io
import os
import zipfile
from pathlib import Path
from collections.abc import Callable
from typing import Any

import numpy as np

from deformap.atomic import atomic_open

FIXED_ZIP_TIME = (1980, 1, 1, 0, 0, 0)
"""The member time stamp of every archive (the earliest a zip file can hold)."""


def write_npz(path: str | os.PathLike[str], arrays: dict[str, Any], compress: bool = False) -> Path:
    """Write ``arrays`` (name -> array, in order) as an ``.npz`` archive at ``path``, atomically.

    ``compress`` deflates the members (fast level 1); ``np.load`` reads the file the same either
    way. No member is pickled. Returns the path written.
    """
    target = Path(path)
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with atomic_open(target, "wb") as handle:
        with zipfile.ZipFile(handle, mode="w", allowZip64=True) as archive:
            for key, value in arrays.items():
                buffer = io.BytesIO()
                np.lib.format.write_array(buffer, np.asanyarray(value), allow_pickle=False)
                info = zipfile.ZipInfo(f"{key}.npy", date_time=FIXED_ZIP_TIME)
                info.external_attr = 0o600 << 16
                archive.writestr(info, buffer.getvalue(), compress_type=method,
                                 compresslevel=1 if compress else None)
    return target


def check_archive_path(path: str, error: Callable[[str, str, str], Exception], what: str) -> None:
    """Raise ``error(path, "<file>", reason)`` unless ``path`` is an existing zip archive: the
    readers of the ``what`` (e.g. "map") format call it first, since ``np.load`` reads any
    ``.npy`` or pickle too and then fails with misleading words."""
    if not os.path.exists(path):
        raise error(path, "<file>", "no such file")
    if os.path.isdir(path):
        raise error(path, "<file>", f"is a folder, expected a {what} file (.npz)")
    if not zipfile.is_zipfile(path):
        raise error(path, "<file>", f"not a readable {what} archive (.npz): not a zip file, or cut short")
