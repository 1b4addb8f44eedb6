"""AlexNet fc6 on the CPU: PyTorch vs ONNX Runtime (random weights, one batch of 16 at 224x224).

Needs torch, onnx and onnxruntime. Prints milliseconds per batch and images per second for each
runtime, and the largest difference between their outputs.

    PYTHONPATH=src python benchmarks/cnn_runtime.py [--batch 16] [--repeats 3]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch

from deformap.features.cnn import build_alexnet, export_onnx


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.manual_seed(0)
    net = build_alexnet()
    x = torch.randn(args.batch, 3, 224, 224)
    with tempfile.TemporaryDirectory() as tmp:
        weights = Path(tmp) / "alexnet.pth"
        torch.save(net.state_dict(), weights)
        session = ort.InferenceSession(str(export_onnx(weights, Path(tmp) / "alexnet.onnx")),
                                       providers=["CPUExecutionProvider"])
    with torch.inference_mode():
        net.readout(x, ["fc6"])  # warm-up
        start = time.perf_counter()
        for _ in range(args.repeats):
            ours = net.readout(x, ["fc6"])[0].numpy()
        t_torch = (time.perf_counter() - start) / args.repeats
    session.run(["fc6"], {"image": x.numpy()})
    start = time.perf_counter()
    for _ in range(args.repeats):
        theirs = session.run(["fc6"], {"image": x.numpy()})[0]
    t_ort = (time.perf_counter() - start) / args.repeats
    print(f"torch {torch.__version__} ({torch.get_num_threads()} threads): {t_torch * 1e3:.0f} ms/batch, "
          f"{args.batch / t_torch:.1f} img/s")
    print(f"onnxruntime {ort.__version__}: {t_ort * 1e3:.0f} ms/batch, {args.batch / t_ort:.1f} img/s")
    print(f"max |difference| {np.abs(ours - theirs).max():.1e}")


if __name__ == "__main__":
    main()
