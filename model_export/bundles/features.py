"""The SVM's inputs: encoder features of fused clouds, computed exactly as the service does."""

from __future__ import annotations

import numpy as np

from service.pipeline.encoder import OnnxEncoder
from service.pipeline.flow import Preprocessing, cloud_feature


def encoder_features(
    clouds: list[np.ndarray], encoder: OnnxEncoder, preprocessing: Preprocessing
) -> np.ndarray:
    """(S, 512) float32 features of fused clouds ((M, 3) float32 metres, gravity frame)."""
    return np.stack([cloud_feature(c, encoder, preprocessing) for c in clouds])
