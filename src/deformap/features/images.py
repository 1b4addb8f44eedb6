"""Finding and reading the images a user names: folders, list files, single files.

This is the only module of :mod:`deformap.features` that touches image files. Order matters: the
i-th image becomes the i-th descriptor, i.e. the i-th pose of a map, so a folder is read in
natural name order (``img2`` before ``img10``) and a list file in its own line order.
"""

from __future__ import annotations

import hashlib
import io
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from deformap.errors import InputError

IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm", ".webp", ".gif"})
"""File endings taken as images when a folder is listed (case-insensitive)."""
LIST_SUFFIXES = frozenset({".txt", ".lst", ".list"})
"""File endings taken as list files: one image path per line, relative to the list's folder."""


class ImageListError(InputError):
    """A named image source that does not exist or yields no image."""


class ImageReadError(InputError):
    """Images that cannot be read or decoded; the message names each of them."""

    def __init__(self, failures: Sequence[tuple[str, str]]) -> None:
        self.failures = tuple(failures)
        shown = "; ".join(f"{name} ({reason})" for name, reason in self.failures[:5])
        more = f"; and {len(self.failures) - 5} more" if len(self.failures) > 5 else ""
        super().__init__(
            f"{len(self.failures)} image(s) cannot be read: {shown}{more} (use --skip-bad to skip them)"
        )


@dataclass(frozen=True)
class ImageRef:
    """One image to describe: where it is on disk and the name it is recorded under.

    ``name`` is the folder-relative file name for a folder source, the line as written for a list
    file, and the path as given for a file named directly.
    """

    path: Path
    name: str


def _natural_key(text: str) -> list[object]:
    # "img2" < "img10": digits compare as numbers, the rest case-insensitively
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", text)]


def _folder_images(folder: Path) -> list[ImageRef]:
    names = [e.name for e in os.scandir(folder) if e.is_file() and Path(e.name).suffix.lower() in IMAGE_SUFFIXES]
    return [ImageRef(folder / n, n) for n in sorted(names, key=_natural_key)]


def _list_file_images(list_file: Path) -> list[ImageRef]:
    refs = []
    for line in list_file.read_text().splitlines():
        entry = line.strip()
        if not entry or entry.startswith("#"):
            continue
        path = Path(entry)
        refs.append(ImageRef(path if path.is_absolute() else list_file.parent / path, entry))
    return refs


def list_images(sources: Sequence[str | os.PathLike[str]]) -> list[ImageRef]:
    """The images named by ``sources``, in order.

    Each source is a folder (its image files, natural name order, not recursive), a list file
    (``.txt``/``.lst``/``.list``: one path per line, relative to the list's folder; blank lines and
    ``#`` comments skipped) or an image file. Sources are concatenated in the order given.

    Raises:
        ImageListError: a source does not exist, or all of them together yield no image.
    """
    refs: list[ImageRef] = []
    for source in sources:
        path = Path(source)
        if path.is_dir():
            found = _folder_images(path)
            if not found:
                raise ImageListError(f"{path}: folder holds no image file ({', '.join(sorted(IMAGE_SUFFIXES))})")
            refs.extend(found)
        elif path.is_file() and path.suffix.lower() in LIST_SUFFIXES:
            refs.extend(_list_file_images(path))
        elif path.is_file():
            refs.append(ImageRef(path, str(source)))
        else:
            raise ImageListError(f"{path}: no such image, folder or list file")
    if not refs:
        raise ImageListError("no image named (the list files are empty)")
    return refs


def read_bytes(ref: ImageRef) -> bytes:
    """The raw bytes of an image file (raises ``OSError`` when it cannot be read)."""
    return ref.path.read_bytes()


def content_hash(data: bytes) -> str:
    """SHA-256 hex digest of an image file's bytes: the cache key of its content."""
    return hashlib.sha256(data).hexdigest()


def decode_image(data: bytes) -> NDArray[np.uint8]:
    """Decode image file bytes to an (H, W, 3) uint8 RGB array (grey and palette images expanded).

    Raises:
        ValueError: the bytes are not an image Pillow can decode (the message says why).
    """
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(io.BytesIO(data)) as img:
            img.load()
            rgb = img.convert("RGB")
    except UnidentifiedImageError:
        raise ValueError("not a recognised image format") from None
    except (OSError, SyntaxError, ValueError) as exc:  # truncated or corrupt files
        raise ValueError(f"corrupt image ({exc})") from None
    arr = np.asarray(rgb, dtype=np.uint8)
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError("empty image")
    return arr
