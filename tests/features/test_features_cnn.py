"""The CNN extractor with a small AlexNet-layout network built here (needs torch; skipped without)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from deformap.errors import InputError
from deformap.features.cnn import IMAGENET_MEAN, IMAGENET_STD, ModelFileError, preprocess

torch = pytest.importorskip("torch")

from deformap.features import images as image_io  # noqa: E402
from deformap.features.cache import DescriptorCache  # noqa: E402
from deformap.features.cnn import CnnExtractor, build_alexnet  # noqa: E402
from deformap.features.extract import extract_descriptors, make_extractor  # noqa: E402
from deformap.features.images import ImageRef  # noqa: E402

WIDTHS = (4, 8, 8, 6, 6, 16, 12, 5)  # AlexNet's layout, narrow enough for a fast test


@pytest.fixture(scope="module")
def weights(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.manual_seed(0)
    net = build_alexnet(WIDTHS)
    for p in net.parameters():  # larger biases keep the ReLUs from zeroing whole layers
        torch.nn.init.normal_(p, std=0.2)
    path = tmp_path_factory.mktemp("model") / "tiny_alexnet.pth"
    torch.save(net.state_dict(), path)
    return path


def _rgb(n: int, seed: int = 0, shape: tuple[int, int] = (120, 160)) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return list(rng.integers(0, 256, (n, *shape, 3), dtype=np.uint8))


def _direct(state: dict, x: np.ndarray, upto: str) -> np.ndarray:
    """AlexNet written with torch.nn.functional straight from the state_dict."""
    f = torch.nn.functional
    t = torch.from_numpy(x)

    def conv(t: object, k: str, stride: int = 1, pad: int = 0) -> object:
        return f.relu(f.conv2d(t, state[f"{k}.weight"], state[f"{k}.bias"], stride=stride, padding=pad))

    t = f.max_pool2d(conv(t, "features.0", 4, 2), 3, 2)
    t = f.max_pool2d(conv(t, "features.3", 1, 2), 3, 2)
    t = conv(conv(t, "features.6", 1, 1), "features.8", 1, 1)
    t = conv(t, "features.10", 1, 1)
    if upto == "conv5":
        return t.flatten(1).numpy()
    t = f.adaptive_avg_pool2d(f.max_pool2d(t, 3, 2), (6, 6)).flatten(1)
    t = f.relu(f.linear(t, state["classifier.1.weight"], state["classifier.1.bias"]))
    if upto == "fc6":
        return t.numpy()
    t = f.relu(f.linear(t, state["classifier.4.weight"], state["classifier.4.bias"]))
    return f.linear(t, state["classifier.6.weight"], state["classifier.6.bias"]).numpy()


@pytest.mark.parametrize(("layer", "dim"), [("fc6", 16), ("fc8", 5), ("conv5", 6 * 13 * 13)])
def test_matches_direct_computation(weights: Path, layer: str, dim: int) -> None:
    images = _rgb(3)
    ext = CnnExtractor(weights, layer=layer, device="cpu")
    out = ext.compute(images)
    assert out.shape == (3, dim) and out.dtype == np.float32
    state = torch.load(weights, weights_only=True)
    np.testing.assert_allclose(out, _direct(state, preprocess(images), layer), rtol=1e-4, atol=1e-4)
    assert np.abs(out).max() > 0  # the check is not vacuous


def test_default_layer_is_fc6_and_record(weights: Path) -> None:
    ext = make_extractor(weights, device="cpu")
    ext.compute(_rgb(1))
    rec = ext.record()
    assert rec["layer"] == "fc6" and rec["dim"] == 16 and rec["widths"] == list(WIDTHS)
    assert rec["preprocessing"]["crop_px"] == 224 and rec["device"] == "cpu"


def test_batching_invariance(weights: Path) -> None:
    images = _rgb(5, seed=3)
    ext = CnnExtractor(weights, device="cpu")
    together = ext.compute(images)
    alone = np.concatenate([ext.compute([img]) for img in images])
    np.testing.assert_allclose(together, alone, rtol=1e-4, atol=1e-4)  # float32 kernels differ by batch size


def test_preprocessing_constant_image() -> None:
    img = np.full((300, 400, 3), (255, 0, 51), dtype=np.uint8)
    x = preprocess([img])
    assert x.shape == (1, 3, 224, 224)
    want = (np.array([1.0, 0.0, 0.2]) - IMAGENET_MEAN) / IMAGENET_STD
    np.testing.assert_allclose(x[0].reshape(3, -1).mean(axis=1), want, atol=1e-5)
    np.testing.assert_allclose(x[0].reshape(3, -1).std(axis=1), 0.0, atol=1e-5)


def test_cache_with_cnn(weights: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from PIL import Image

    refs = []
    for i, img in enumerate(_rgb(4, seed=5)):
        Image.fromarray(img).save(tmp_path / f"{i}.png")
        refs.append(ImageRef(tmp_path / f"{i}.png", f"{i}.png"))
    cache = DescriptorCache(tmp_path / "cache")
    ext = CnnExtractor(weights, device="cpu")
    first = extract_descriptors(refs, ext, cache, batch=3)
    calls = [0]
    real = image_io.decode_image
    monkeypatch.setattr(image_io, "decode_image", lambda d: (calls.__setitem__(0, calls[0] + 1), real(d))[1])
    second = extract_descriptors(refs, ext, cache, batch=3)
    assert calls[0] == 0 and second.cached == 4
    np.testing.assert_array_equal(first.descriptors, second.descriptors)
    fc7 = extract_descriptors(refs, CnnExtractor(weights, layer="fc7", device="cpu"), cache)
    assert fc7.computed == 4 and fc7.dim == 12  # another layer is another cache entry


def test_bad_weight_files(tmp_path: Path, weights: Path) -> None:
    (tmp_path / "junk.pth").write_bytes(b"not torch")
    with pytest.raises(ModelFileError, match="junk.pth"):
        CnnExtractor(tmp_path / "junk.pth")
    state = torch.load(weights, weights_only=True)
    state["features.3.weight"] = torch.zeros(8, 3, 5, 5)
    torch.save(state, tmp_path / "wrong.pth")
    with pytest.raises(ModelFileError, match="features.3.weight"):
        CnnExtractor(tmp_path / "wrong.pth")
    with pytest.raises(InputError, match="unknown layer"):
        CnnExtractor(weights, layer="fc9")
    if not torch.cuda.is_available():
        with pytest.raises(InputError, match="CUDA"):
            CnnExtractor(weights, device="cuda")


def test_onnx_export_matches_torch(weights: Path, tmp_path: Path) -> None:
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    from deformap.features.cnn import export_onnx
    from deformap.features.onnx_model import OnnxExtractor

    onnx_path = export_onnx(weights, tmp_path / "tiny.onnx")
    images = _rgb(3, seed=7)
    for layer in ("fc6", "conv3"):
        ours = OnnxExtractor(onnx_path, layer=layer, device="cpu").compute(images)
        ref = CnnExtractor(weights, layer=layer, device="cpu").compute(images)
        np.testing.assert_allclose(ours, ref, rtol=1e-4, atol=1e-4)
    with pytest.raises(InputError, match="no output"):
        OnnxExtractor(onnx_path, layer="fc9")
