"""The CNN descriptor: an AlexNet layer (fc6 by default, as in the paper) read out with PyTorch.

Optional: needs ``pip install deformap[cnn-torch]`` (torch). torch is imported inside the functions, so
importing this module costs nothing and the rest of deformap works without torch.

The network is AlexNet as torchvision defines it (Krizhevsky et al. 2012, the single-tower
variant), written out here because torchvision is not a dependency. The weights are a local
PyTorch ``state_dict`` file whose keys are torchvision's (``features.0.weight`` ...
``classifier.6.bias``), e.g. torchvision's ``alexnet-owt-7be5be79.pth``; nothing is downloaded.
The channel and unit counts are read from the tensors' shapes, so a narrower network with the
same layout loads too (the tests build one); kernel sizes, strides and pooling are AlexNet's.

Layers that can be read out (each flattened to one vector per image):
``conv1`` .. ``conv5`` (after their ReLU), ``pool5`` (after the adaptive 6x6 average pool),
``fc6`` and ``fc7`` (after their ReLU: Caffe's in-place ReLU makes its ``fc6`` blob exactly this),
``fc8`` (the class scores). Dropout is inactive (evaluation mode).

Preprocessing is the model's own (torchvision's ImageNet recipe): resize the shorter side to 256
pixels (bilinear, antialiased), centre-crop 224 x 224, scale to [0, 1], subtract the ImageNet mean
(0.485, 0.456, 0.406) and divide by its standard deviation (0.229, 0.224, 0.225), per RGB channel.
"""

from __future__ import annotations

import hashlib
import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from deformap.errors import InputError

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
RESIZE_PX = 256
CROP_PX = 224
DEFAULT_LAYER = "fc6"
PREPROCESSING_VERSION = "imagenet-r256-c224-v1"

_CONV_KEYS = ("features.0", "features.3", "features.6", "features.8", "features.10")
_CONV_KERNELS = (11, 5, 3, 3, 3)
_FC_KEYS = ("classifier.1", "classifier.4", "classifier.6")
# each readout's step in the chain features[0..12], avgpool, flatten, classifier[0..6]
_READOUT_STEP = {
    "conv1": 1,
    "conv2": 4,
    "conv3": 7,
    "conv4": 9,
    "conv5": 11,
    "pool5": 14,
    "fc6": 17,
    "fc7": 20,
    "fc8": 21,
}
LAYERS = tuple(_READOUT_STEP)
"""Layer names :class:`CnnExtractor` can read out."""


class ModelFileError(InputError):
    """A weights file that is missing, unreadable, or not an AlexNet-layout state_dict."""

    def __init__(self, path: str | os.PathLike[str], problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{path}: model weights: {problem}")


def _require_torch() -> Any:
    try:
        import torch
    except ModuleNotFoundError:
        raise InputError(
            "a .pth model needs PyTorch: pip install 'deformap[cnn-torch]' (or omit --model to use "
            "the weight-free patch-normalised descriptor)"
        ) from None
    return torch


def file_sha256(path: str | os.PathLike[str]) -> str:
    """SHA-256 hex digest of a file, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def alexnet_widths(state: dict[str, Any], path: str | os.PathLike[str] = "<state_dict>") -> tuple[int, ...]:
    """The 8 layer widths (5 conv channel counts, 3 fc unit counts) of an AlexNet-layout state_dict.

    Raises:
        ModelFileError: a key is missing or a tensor's shape does not fit the AlexNet layout.
    """
    widths: list[int] = []
    in_ch = 3
    for key, kernel in zip(_CONV_KEYS, _CONV_KERNELS):
        w = state.get(f"{key}.weight")
        if w is None or f"{key}.bias" not in state:
            raise ModelFileError(path, f"missing {key}.weight/bias (expected torchvision's alexnet keys)")
        if tuple(w.shape[1:]) != (in_ch, kernel, kernel):
            raise ModelFileError(
                path, f"{key}.weight has shape {tuple(w.shape)}, expected (C, {in_ch}, {kernel}, {kernel})"
            )
        in_ch = int(w.shape[0])
        widths.append(in_ch)
    in_units = in_ch * 6 * 6
    for key in _FC_KEYS:
        w = state.get(f"{key}.weight")
        if w is None or f"{key}.bias" not in state:
            raise ModelFileError(path, f"missing {key}.weight/bias (expected torchvision's alexnet keys)")
        if w.ndim != 2 or int(w.shape[1]) != in_units:
            raise ModelFileError(path, f"{key}.weight has shape {tuple(w.shape)}, expected (U, {in_units})")
        in_units = int(w.shape[0])
        widths.append(in_units)
    return tuple(widths)


def build_alexnet(widths: Sequence[int] = (64, 192, 384, 256, 256, 4096, 4096, 1000)) -> Any:
    """An AlexNet ``torch.nn.Module`` with torchvision's module names and the given layer widths.

    The default widths are AlexNet's; the module is in evaluation mode.
    """
    torch = _require_torch()
    nn = torch.nn
    c1, c2, c3, c4, c5, f6, f7, f8 = (int(w) for w in widths)

    class AlexNet(nn.Module):  # type: ignore[misc,name-defined]
        def __init__(self) -> None:
            super().__init__()
            self.features = nn.Sequential(
                nn.Conv2d(3, c1, kernel_size=11, stride=4, padding=2),
                nn.ReLU(),
                nn.MaxPool2d(kernel_size=3, stride=2),
                nn.Conv2d(c1, c2, kernel_size=5, padding=2),
                nn.ReLU(),
                nn.MaxPool2d(kernel_size=3, stride=2),
                nn.Conv2d(c2, c3, kernel_size=3, padding=1),
                nn.ReLU(),
                nn.Conv2d(c3, c4, kernel_size=3, padding=1),
                nn.ReLU(),
                nn.Conv2d(c4, c5, kernel_size=3, padding=1),
                nn.ReLU(),
                nn.MaxPool2d(kernel_size=3, stride=2),
            )
            self.avgpool = nn.AdaptiveAvgPool2d((6, 6))
            self.classifier = nn.Sequential(
                nn.Dropout(p=0.5),
                nn.Linear(c5 * 6 * 6, f6),
                nn.ReLU(),
                nn.Dropout(p=0.5),
                nn.Linear(f6, f7),
                nn.ReLU(),
                nn.Linear(f7, f8),
            )

        def readout(self, x: Any, layers: Sequence[str]) -> list[Any]:
            """The activations of ``layers`` for a (B, 3, H, W) batch, each flattened to (B, D).

            One forward pass, stopped after the deepest layer asked for.
            """
            chain = [*self.features, self.avgpool, torch.nn.Flatten(1), *self.classifier]
            at = {name: _READOUT_STEP[name] for name in layers}
            found: dict[int, Any] = {}
            for step, module in enumerate(chain[: max(at.values()) + 1]):
                x = module(x)
                found[step] = x
            return [torch.flatten(found[at[name]], 1) for name in layers]

        def forward(self, x: Any) -> Any:
            return self.readout(x, ["fc8"])[0]

    return AlexNet().eval()


def load_state_dict(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The tensors of a weights file: a bare state_dict, or one under a "state_dict"/"model" key.

    Loaded with ``weights_only=True`` (no code from the file runs); a ``module.`` prefix (from
    ``DataParallel``) is removed.
    """
    torch = _require_torch()
    if not Path(path).is_file():
        raise ModelFileError(path, "no such file")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a bad file; all mean "not loadable"
        raise ModelFileError(path, f"not a loadable PyTorch weights file ({type(exc).__name__}: {exc})") from None
    for wrapper in ("state_dict", "model"):
        if isinstance(obj, dict) and isinstance(obj.get(wrapper), dict):
            obj = obj[wrapper]
    if not isinstance(obj, dict) or not all(isinstance(k, str) for k in obj):
        raise ModelFileError(path, f"expected a state_dict (a dict of tensors), got {type(obj).__name__}")
    return {k.removeprefix("module."): v for k, v in obj.items()}


def preprocessing_record() -> dict[str, Any]:
    """The ImageNet preprocessing every CNN runtime here applies, as recorded in outputs."""
    return {
        "resize_shorter_px": RESIZE_PX,
        "crop_px": CROP_PX,
        "mean": list(IMAGENET_MEAN),
        "std": list(IMAGENET_STD),
    }


def preprocess(images: Sequence[NDArray[np.uint8]], resize_px: int = RESIZE_PX, crop_px: int = CROP_PX) -> NDArray[np.float32]:
    """(B, 3, crop, crop) float32 network input from (H, W, 3) uint8 RGB images (see module docstring)."""
    from PIL import Image

    mean = np.asarray(IMAGENET_MEAN, dtype=np.float32)[:, None, None]
    std = np.asarray(IMAGENET_STD, dtype=np.float32)[:, None, None]
    out = np.empty((len(images), 3, crop_px, crop_px), dtype=np.float32)
    for i, rgb in enumerate(images):
        h, w = rgb.shape[:2]
        scale = resize_px / min(h, w)
        size = (max(crop_px, round(w * scale)), max(crop_px, round(h * scale)))
        resized = Image.fromarray(rgb).resize(size, Image.Resampling.BILINEAR)
        left = int(round((size[0] - crop_px) / 2.0))
        top = int(round((size[1] - crop_px) / 2.0))
        crop = np.asarray(resized, dtype=np.float32)[top : top + crop_px, left : left + crop_px]
        out[i] = (crop.transpose(2, 0, 1) / 255.0 - mean) / std
    return out


def choose_device(device: str = "auto") -> str:
    """"cuda" when asked, or for "auto" when a GPU is present; else "cpu"."""
    torch = _require_torch()
    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cuda" and not torch.cuda.is_available():
        raise InputError("--device cuda: no CUDA GPU is available to PyTorch")
    if device not in ("cpu", "cuda"):
        raise InputError(f"--device: expected auto, cpu or cuda, got {device!r}")
    return device


class CnnExtractor:
    """One AlexNet layer as an image descriptor (the extractor interface of :mod:`.extract`).

    Args:
        weights: a local weights file (see the module docstring).
        layer: one of :data:`LAYERS`; default ``fc6`` (4,096-d with AlexNet's weights).
        device: "auto" (a GPU when one is present, else the CPU), "cpu" or "cuda".
    """

    def __init__(self, weights: str | os.PathLike[str], layer: str = DEFAULT_LAYER, device: str = "auto") -> None:
        if layer not in _READOUT_STEP:
            raise InputError(f"--layer: unknown layer {layer!r}; choose one of {', '.join(LAYERS)}")
        torch = _require_torch()
        state = load_state_dict(weights)
        widths = alexnet_widths(state, weights)
        self._net = build_alexnet(widths)
        try:
            self._net.load_state_dict(state, strict=True)
        except RuntimeError as exc:
            raise ModelFileError(weights, f"does not fit AlexNet ({' '.join(str(exc).split())[:300]})") from None
        self.device = choose_device(device)
        self._net.to(self.device)
        self._torch = torch
        self.weights_path = str(weights)
        self.weights_sha256 = file_sha256(weights)
        self.widths = widths
        self.layer = layer
        # the cache key: the exact weights and the preprocessing (the layer is keyed separately)
        self.model_id = f"alexnet-{self.weights_sha256[:16]}-{PREPROCESSING_VERSION}"
        self.dim: int | None = None

    def record(self) -> dict[str, Any]:
        return {
            "kind": "cnn",
            "architecture": "alexnet",
            "model_id": self.model_id,
            "layer": self.layer,
            "weights_file": Path(self.weights_path).name,
            "weights_sha256": self.weights_sha256,
            "widths": list(self.widths),
            "preprocessing": preprocessing_record(),
            "device": self.device,
            "runtime": f"torch {self._torch.__version__}",
            "dim": self.dim,
        }

    def compute(self, images: Sequence[NDArray[np.uint8]]) -> NDArray[np.float32]:
        """(len(images), D) float32 activations of the layer for (H, W, 3) uint8 RGB images."""
        torch = self._torch
        batch = torch.from_numpy(preprocess(images)).to(self.device)
        with torch.inference_mode():
            out = self._net.readout(batch, [self.layer])[0]
        result = out.float().cpu().numpy().astype(np.float32, copy=False)
        self.dim = int(result.shape[1])
        return result


def export_onnx(weights: str | os.PathLike[str], out_path: str | os.PathLike[str], opset: int = 17) -> Path:
    """Convert an AlexNet weights file to an ONNX model for :class:`deformap.features.onnx_model.OnnxExtractor`.

    The model takes ``image`` (B, 3, 224, 224) preprocessed as :func:`preprocess` does and has one
    output per readout layer, named as in :data:`LAYERS`, so one file serves every ``--layer``.
    Needs torch (and the ``onnx`` package) once; running the exported model needs only
    onnxruntime. Written atomically; returns the path.
    """
    torch = _require_torch()
    from deformap.atomic import atomic_open

    state = load_state_dict(weights)
    net = build_alexnet(alexnet_widths(state, weights))
    net.load_state_dict(state, strict=True)

    class AllLayers(torch.nn.Module):  # type: ignore[misc,name-defined]
        def __init__(self) -> None:
            super().__init__()
            self.net = net

        def forward(self, x: Any) -> Any:
            return tuple(self.net.readout(x, LAYERS))

    example = torch.zeros(1, 3, CROP_PX, CROP_PX)
    target = Path(out_path)
    # the TorchScript exporter: deprecated in torch 2.9+, but the new one needs onnxscript too
    with atomic_open(target, "wb") as handle, warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            AllLayers().eval(),
            (example,),
            handle,
            input_names=["image"],
            output_names=list(LAYERS),
            dynamic_axes={"image": {0: "batch"}, **{name: {0: "batch"} for name in LAYERS}},
            opset_version=opset,
            dynamo=False,
        )
    return target
