"""Extraction orchestration and ``deformap features``: cache, batching, bad images, map output."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from deformap.cli.app import main
from deformap.errors import InputError
from deformap.features import images as image_io
from deformap.features.cache import DescriptorCache
from deformap.io.descriptors import DescriptorSet, read_descriptors
from deformap.features.extract import attach_to_map, extract_descriptors, make_extractor
from deformap.features.images import ImageReadError, list_images
from deformap.features.patchnorm import PatchNormExtractor, patchnorm_descriptors
from deformap.io.map import read_map, write_map
from deformap.testing.maps import straight_road_map


def _images(folder: Path, n: int, seed: int = 0) -> np.ndarray:
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    arrays = rng.integers(0, 256, (n, 48, 96, 3), dtype=np.uint8)
    for i, arr in enumerate(arrays):
        Image.fromarray(arr).save(folder / f"frame{i:03d}.png")
    return arrays


@pytest.fixture
def decode_counter(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    calls = [0]
    real = image_io.decode_image

    def counting(data: bytes) -> np.ndarray:
        calls[0] += 1
        return real(data)

    monkeypatch.setattr(image_io, "decode_image", counting)
    return calls


def test_descriptors_match_direct_computation_in_order(tmp_path: Path) -> None:
    arrays = _images(tmp_path / "im", 5)
    result = extract_descriptors(list_images([tmp_path / "im"]), PatchNormExtractor(), batch=2)
    np.testing.assert_allclose(result.descriptors, patchnorm_descriptors(arrays), atol=1e-6)
    assert result.image_names == tuple(f"frame{i:03d}.png" for i in range(5))
    assert (result.cached, result.computed, result.dim) == (0, 5, 2048)


def test_batch_size_does_not_change_results(tmp_path: Path) -> None:
    _images(tmp_path / "im", 7)
    refs = list_images([tmp_path / "im"])
    one = extract_descriptors(refs, PatchNormExtractor(), batch=1).descriptors
    many = extract_descriptors(refs, PatchNormExtractor(), batch=3).descriptors
    np.testing.assert_array_equal(one, many)


def test_second_run_decodes_no_image(tmp_path: Path, decode_counter: list[int]) -> None:
    _images(tmp_path / "im", 6)
    refs = list_images([tmp_path / "im"])
    cache = DescriptorCache(tmp_path / "cache")
    first = extract_descriptors(refs, PatchNormExtractor(), cache, batch=4)
    assert decode_counter[0] == 6 and first.computed == 6
    second = extract_descriptors(refs, PatchNormExtractor(), cache, batch=4)
    assert decode_counter[0] == 6  # nothing decoded again
    assert (second.cached, second.computed) == (6, 0)
    np.testing.assert_array_equal(first.descriptors, second.descriptors)


def test_cache_is_keyed_by_content_not_name(tmp_path: Path, decode_counter: list[int]) -> None:
    _images(tmp_path / "im", 2)
    cache = DescriptorCache(tmp_path / "cache")
    extract_descriptors(list_images([tmp_path / "im"]), PatchNormExtractor(), cache)
    (tmp_path / "im" / "frame000.png").rename(tmp_path / "im" / "renamed.png")
    Image.fromarray(np.zeros((48, 96, 3), np.uint8)).save(tmp_path / "im" / "frame001.png")  # new content
    again = extract_descriptors(list_images([tmp_path / "im"]), PatchNormExtractor(), cache)
    assert (again.cached, again.computed) == (1, 1)
    assert decode_counter[0] == 3


def test_bad_images_are_named_or_skipped(tmp_path: Path) -> None:
    _images(tmp_path / "im", 3)
    (tmp_path / "im" / "frame001.png").write_bytes(b"garbage")
    (tmp_path / "im" / "frame002.png").write_bytes(b"")
    refs = list_images([tmp_path / "im"])
    with pytest.raises(ImageReadError) as info:
        extract_descriptors(refs, PatchNormExtractor())
    assert "frame001.png" in str(info.value) and "frame002.png" in str(info.value)
    kept = extract_descriptors(refs, PatchNormExtractor(), skip_bad=True)
    assert kept.image_names == ("frame000.png",)
    assert [n for n, _ in kept.skipped] == ["frame001.png", "frame002.png"]


def test_layer_without_model_is_an_input_error() -> None:
    with pytest.raises(InputError, match="--model"):
        make_extractor(None, "fc6")


def test_attach_to_map_checks_counts_and_names() -> None:
    m = straight_road_map(length=4).replace(image_names=("a.png", "b.png", "c.png", "d.png"))
    desc = np.ones((4, 3), np.float32)
    ds = DescriptorSet(desc, ("x/a.png", "x/b.png", "x/c.png", "x/d.png"), {"kind": "test"})
    out = attach_to_map(m, ds)
    assert out.descriptor_dim == 3 and out.metadata["descriptor"] == {"kind": "test"}
    np.testing.assert_array_equal(out.poses, m.poses)
    with pytest.raises(InputError, match="pose 1"):
        attach_to_map(m, DescriptorSet(desc, ("a.png", "c.png", "b.png", "d.png")))
    with pytest.raises(InputError, match="4 poses but 1 images"):
        attach_to_map(m, DescriptorSet(desc[:1], ("a.png",)))


# -- the command line ------------------------------------------------------------------------


def _run(args: list[str]) -> int:
    with pytest.raises(SystemExit) as info:
        main(args)
    return int(info.value.code)


def test_cli_writes_descriptor_file_and_json(tmp_path: Path) -> None:
    arrays = _images(tmp_path / "im", 4)
    out, js = tmp_path / "out" / "d.npz", tmp_path / "g.json"
    assert _run(["features", str(tmp_path / "im"), "-o", str(out), "--json", str(js), "--batch", "3"]) == 0
    ds = read_descriptors(out)
    np.testing.assert_allclose(ds.descriptors, patchnorm_descriptors(arrays), atol=1e-6)
    assert ds.extractor["kind"] == "patchnorm"
    payload = json.loads(js.read_text())
    assert {k: payload[k] for k in ("images", "dim", "cached")} == {"images": 4, "dim": 2048, "cached": 0}
    assert payload["seconds"] >= 0 and "config" in payload and "seed" in payload
    assert payload["model"]["layer"] == "patchnorm"
    assert (tmp_path / "out" / ".deformap-cache").is_dir()  # default cache beside the output
    assert _run(["features", str(tmp_path / "im"), "-o", str(out), "--json", str(js)]) == 0
    assert json.loads(js.read_text())["cached"] == 4


def test_cli_bad_image_exits_2_naming_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _images(tmp_path / "im", 2)
    (tmp_path / "im" / "broken.png").write_bytes(b"nope")
    out, js = tmp_path / "d.npz", tmp_path / "g.json"
    assert _run(["features", str(tmp_path / "im"), "-o", str(out), "--no-cache"]) == 2
    assert "broken.png" in capsys.readouterr().err and not out.exists()
    assert _run(["features", str(tmp_path / "im"), "-o", str(out), "--skip-bad", "--json", str(js)]) == 0
    payload = json.loads(js.read_text())
    assert payload["images"] == 2 and payload["skipped"][0]["name"] == "broken.png"
    assert read_descriptors(out).skipped[0]["name"] == "broken.png"


def test_cli_map_replaces_descriptors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    arrays = _images(tmp_path / "im", 5)
    base = straight_road_map(length=5)
    write_map(tmp_path / "m.npz", base)
    out = tmp_path / "m2.npz"
    assert _run(["features", str(tmp_path / "im"), "--map", str(tmp_path / "m.npz"), "-o", str(out),
                 "--cache", str(tmp_path / "c")]) == 0
    m = read_map(out)
    np.testing.assert_allclose(m.descriptors, patchnorm_descriptors(arrays), atol=1e-6)
    np.testing.assert_array_equal(m.odometry, base.odometry)
    assert m.image_names == tuple(f"frame{i:03d}.png" for i in range(5))
    write_map(tmp_path / "short.npz", straight_road_map(length=3))
    assert _run(["features", str(tmp_path / "im"), "--map", str(tmp_path / "short.npz"), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "3 poses" in err and "5 images" in err


def test_cli_usage_errors(tmp_path: Path) -> None:
    _images(tmp_path / "im", 1)
    out = str(tmp_path / "d.npz")
    assert _run(["features", str(tmp_path / "im"), "-o", out, "--layer", "fc6"]) == 2
    assert _run(["features", str(tmp_path / "missing"), "-o", out]) == 2
    assert _run(["features", str(tmp_path / "im"), "-o", out, "--size", "60x32"]) == 2
    assert _run(["features", str(tmp_path / "im"), "-o", out, "--batch", "0"]) == 2
    assert _run(["features", str(tmp_path / "im"), "-o", out, "--model", str(tmp_path / "none.onnx")]) == 2
