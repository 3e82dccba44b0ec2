"""int8 dynamic quantisation of an exported encoder (ONNX Runtime's `quantize_dynamic`).

The weights are stored as int8 with one scale per tensor; activations are quantised at run
time with a scale computed over the whole input batch, so a cloud's feature depends a little
on the clouds encoded beside it. The pipeline always encodes one capture's draws together
(`flow.encoder_feature`), in fitting and in serving, so the same capture gives the same bits.
The quantised file is a pure function of the float32 one (tested: the same bytes twice).
"""

from __future__ import annotations

import logging
from pathlib import Path

from onnxruntime.quantization import QuantType, quantize_dynamic

from service.bundle import sha256_file

# Where every command that needs the int8 encoder writes it, named by the float32 file's hash.
QUANTIZED_CACHE = Path("data/cache/quantization")


def quantize_encoder(src: Path, dst: Path) -> Path:
    """Write the int8 dynamically quantised `src` (float32 ONNX encoder) to `dst`."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    root = logging.getLogger()
    level = root.level
    # quantize_dynamic logs a warning on the root logger that shape inference was not run
    # first; the encoder's shapes are already inferred at export.
    root.setLevel(logging.ERROR)
    try:
        quantize_dynamic(str(src), str(dst), weight_type=QuantType.QInt8)
    finally:
        root.setLevel(level)
    return dst


def quantized(src: Path, cache: Path = QUANTIZED_CACHE) -> Path:
    """`quantize_encoder` of `src` into `cache`, named by the float32 file's hash."""
    return quantize_encoder(src, cache / f"encoder_int8_{sha256_file(src)[:12]}.onnx")
