"""The k-NN convolution encoder, run by ONNX Runtime."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnxruntime as ort

from service.errors import BundleError

FEATURE_DIM = 512


class OnnxEncoder:
    """Maps normalised clouds and their neighbour indices to 512-D global features."""

    def __init__(self, path: Path, threads: int = 2) -> None:
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        # ONNX Runtime's threads spin for a while after each run by default, waiting for the
        # next; on 2 cores that took a core from whatever the request does next (the
        # descriptors, the segmentation of a request beside it). They sleep instead; the
        # results are the same bits (tested at 1 and 2 threads).
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        # Without the memory pattern, each intermediate tensor is taken from the arena as it is
        # made and handed back when it dies, instead of one block planned for all of them at
        # once: the four draws' run holds 35 MiB instead of 62, as fast, the same bits
        # (measured on the default bundle's encoder; tested).
        options.enable_mem_pattern = False
        try:
            self.session = ort.InferenceSession(
                str(path), sess_options=options, providers=["CPUExecutionProvider"]
            )
        except Exception as exc:  # onnxruntime raises its own untyped errors
            raise BundleError(f"{path.name} is not a loadable ONNX model: {exc}") from exc
        inputs = {i.name: i for i in self.session.get_inputs()}
        outputs = [o.name for o in self.session.get_outputs()]
        if set(inputs) != {"points", "knn"} or outputs != ["feature"]:
            raise BundleError(
                f"{path.name} must take inputs points and knn and give feature; it takes "
                f"{sorted(inputs)} and gives {outputs}."
            )
        self.k = int(inputs["knn"].shape[2])

    def features(self, points: np.ndarray, knn: np.ndarray) -> np.ndarray:
        """Encode a batch of clouds.

        Parameters
        ----------
        points : (B, n, 3) float32, zero mean, unit ball, gravity-aligned.
        knn : (B, n, k) int64 neighbour indices, each point first.

        Returns
        -------
        (B, 512) float32.
        """
        (feature,) = self.session.run(
            ["feature"],
            {"points": np.ascontiguousarray(points, np.float32), "knn": knn.astype(np.int64)},
        )
        return np.asarray(feature, dtype=np.float32)
