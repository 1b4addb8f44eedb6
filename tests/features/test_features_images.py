"""Finding and decoding images: folder order, list files, errors that name the source."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from deformap.features.images import ImageListError, ImageReadError, decode_image, list_images


def _png(path: Path, value: int = 0, size: tuple[int, int] = (8, 4), mode: str = "L") -> Path:
    Image.new(mode, size, value).save(path)
    return path


def test_folder_in_natural_order_and_skips_non_images(tmp_path: Path) -> None:
    for name in ("img10.png", "img2.png", "img1.JPG", "notes.md"):
        if name.endswith("md"):
            (tmp_path / name).write_text("x")
        else:
            _png(tmp_path / name) if name.endswith("png") else Image.new("RGB", (4, 4)).save(tmp_path / name, "JPEG")
    assert [r.name for r in list_images([tmp_path])] == ["img1.JPG", "img2.png", "img10.png"]


def test_list_file_keeps_its_order_relative_to_its_folder(tmp_path: Path) -> None:
    sub = tmp_path / "cam"
    sub.mkdir()
    _png(sub / "b.png")
    _png(sub / "a.png")
    lst = tmp_path / "order.txt"
    lst.write_text("# map order\ncam/b.png\n\ncam/a.png\n")
    refs = list_images([lst])
    assert [r.name for r in refs] == ["cam/b.png", "cam/a.png"]
    assert refs[0].path == sub / "b.png"


def test_missing_source_and_empty_folder(tmp_path: Path) -> None:
    with pytest.raises(ImageListError, match="nope"):
        list_images([tmp_path / "nope"])
    with pytest.raises(ImageListError, match="no image file"):
        list_images([tmp_path])


def test_decode_grey_gives_rgb(tmp_path: Path) -> None:
    arr = decode_image(_png(tmp_path / "g.png", value=77).read_bytes())
    assert arr.shape == (4, 8, 3) and arr.dtype == np.uint8 and (arr == 77).all()


def test_decode_rejects_garbage_and_truncated_files() -> None:
    with pytest.raises(ValueError, match="not a recognised image"):
        decode_image(b"hello")
    buf = io.BytesIO()
    Image.new("RGB", (64, 64), (1, 2, 3)).save(buf, "PNG")
    with pytest.raises(ValueError):
        decode_image(buf.getvalue()[:60])


def test_read_error_names_images() -> None:
    err = ImageReadError([(f"f{i}.png", "broken") for i in range(7)])
    assert "7 image(s)" in str(err) and "f0.png (broken)" in str(err) and "and 2 more" in str(err)
