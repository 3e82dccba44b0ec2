"""Export the trained encoder to ONNX: inputs `points`, `knn`; output the 512-D `feature`."""

from __future__ import annotations

import warnings
from pathlib import Path

import torch

from model_export.training.network import Encoder
from service.pipeline.flow import Preprocessing

INPUT_NAMES = ["points", "knn"]
OUTPUT_NAMES = ["feature"]
OPSET = 17


def export_encoder(
    encoder: Encoder, path: Path, n_points: int = Preprocessing.n_points, k: int = Preprocessing.k
) -> Path:
    """Write `encoder` (in eval mode) as ONNX with dynamic batch and point count."""
    encoder = encoder.eval()
    points = torch.zeros(2, n_points, 3, dtype=torch.float32)
    knn = torch.zeros(2, n_points, k, dtype=torch.int64)
    path.parent.mkdir(parents=True, exist_ok=True)
    # The TorchScript exporter is deprecated but needs no onnxscript and handles the gather's
    # dynamic axes; its deprecation notice is not actionable here.
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            encoder,
            (points, knn),
            str(path),
            input_names=INPUT_NAMES,
            output_names=OUTPUT_NAMES,
            dynamic_axes={
                "points": {0: "batch", 1: "n_points"},
                "knn": {0: "batch", 1: "n_points"},
                "feature": {0: "batch"},
            },
            opset_version=OPSET,
            dynamo=False,
        )
    return path
