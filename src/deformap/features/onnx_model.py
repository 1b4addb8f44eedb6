"""The CNN descriptor run by ONNX Runtime: an exported AlexNet (see :func:`deformap.features.cnn.export_onnx`).

Optional: needs onnxruntime (``pip install deformap[cnn]``); imported inside the class. On a
two-core CPU ONNX Runtime ran AlexNet fc6 1.5-2.2 times as fast as PyTorch 2.13 and installs in
a tenth of the space (see docs/features.md), which is why it is the runtime the ``cnn`` extra
installs. Preprocessing is the same as the PyTorch extractor's (:func:`deformap.features.cnn.preprocess`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from deformap.errors import InputError
from deformap.features.cnn import (
    DEFAULT_LAYER,
    PREPROCESSING_VERSION,
    ModelFileError,
    file_sha256,
    preprocess,
    preprocessing_record,
)


class OnnxExtractor:
    """One output of an exported ONNX model as an image descriptor.

    Args:
        model: a ``.onnx`` file with input ``image`` (B, 3, 224, 224) and one output per layer.
        layer: the output to read (default ``fc6``).
        device: "auto" (CUDA when onnxruntime has its CUDA provider), "cpu" or "cuda".
    """

    def __init__(self, model: str | os.PathLike[str], layer: str = DEFAULT_LAYER, device: str = "auto") -> None:
        try:
            import onnxruntime as ort
        except ModuleNotFoundError:
            raise InputError(
                "an .onnx model needs onnxruntime: pip install 'deformap[cnn]' (or omit --model to use "
                "the weight-free patch-normalised descriptor)"
            ) from None
        if not Path(model).is_file():
            raise ModelFileError(model, "no such file")
        available = ort.get_available_providers()
        has_cuda = "CUDAExecutionProvider" in available
        if device == "cuda" and not has_cuda:
            raise InputError("--device cuda: onnxruntime has no CUDA provider (install onnxruntime-gpu)")
        if device not in ("auto", "cpu", "cuda"):
            raise InputError(f"--device: expected auto, cpu or cuda, got {device!r}")
        use_cuda = has_cuda and device != "cpu"
        providers = ["CUDAExecutionProvider", "CPUExecutionProvider"] if use_cuda else ["CPUExecutionProvider"]
        try:
            self._session = ort.InferenceSession(str(model), providers=providers)
        except Exception as exc:  # onnxruntime raises its own types for a bad file
            raise ModelFileError(model, f"not a loadable ONNX model ({type(exc).__name__}: {exc})") from None
        outputs = [o.name for o in self._session.get_outputs()]
        if layer not in outputs:
            raise InputError(f"--layer: {model} has no output {layer!r}; it has {', '.join(outputs)}")
        inputs = self._session.get_inputs()
        if len(inputs) != 1:
            raise ModelFileError(model, f"expected one input (the image batch), got {len(inputs)}")
        self._input = inputs[0].name
        self._ort_version = ort.__version__
        self.device = "cuda" if use_cuda else "cpu"
        self.model_path = str(model)
        self.model_sha256 = file_sha256(model)
        self.layer = layer
        self.model_id = f"onnx-{self.model_sha256[:16]}-{PREPROCESSING_VERSION}"
        self.dim: int | None = None

    def record(self) -> dict[str, Any]:
        return {
            "kind": "cnn",
            "architecture": "onnx",
            "model_id": self.model_id,
            "layer": self.layer,
            "weights_file": Path(self.model_path).name,
            "weights_sha256": self.model_sha256,
            "preprocessing": preprocessing_record(),
            "device": self.device,
            "runtime": f"onnxruntime {self._ort_version}",
            "dim": self.dim,
        }

    def compute(self, images: Sequence[NDArray[np.uint8]]) -> NDArray[np.float32]:
        """(len(images), D) float32 activations of the output for (H, W, 3) uint8 RGB images."""
        (out,) = self._session.run([self.layer], {self._input: preprocess(images)})
        result = np.asarray(out, dtype=np.float32).reshape(len(images), -1)
        self.dim = int(result.shape[1])
        return result
