"""The Open Inference Protocol v2 (KServe v2, Triton) over REST, beside the /v1 routes.

Model `{name}` is the bundle id; its one version is "1". Inputs: `depth` (UINT16 millimetres or
FP32 metres, [N, H, W]), `intrinsics` (FP64 [4] fx fy cx cy, or [3, 3] K), `T_world_camera`
(FP64 [4, 4] or [N, 4, 4]) and `T_world_gripper` (FP64 [N, 4, 4]); request parameters
`confidence_threshold` and `floor_z_m` as in /v1/classify's meta. Outputs: `probabilities`
(FP32 [C], classes in the model metadata) and `label` (BYTES [1]). Tensors travel as JSON or,
with the binary tensor data extension, after the JSON header (`Inference-Header-Content-Length`,
`binary_data_size`, `binary_data`). Errors are `{"error": ...}` (and the stable `code`).
"""

from __future__ import annotations

import json
import struct
from typing import Any

import numpy as np

from service.bundle import Bundle
from service.errors import InvalidCapture, InvalidRequest, ModelNotFound
from service.pipeline.capture import Capture, Intrinsics, validate_capture

HEADER_LENGTH = "inference-header-content-length"
VERSION = "1"
DTYPES = {"UINT16": np.uint16, "FP32": np.float32, "FP64": np.float64, "INT64": np.int64}
INPUTS = ("depth", "intrinsics", "T_world_camera", "T_world_gripper")
OUTPUTS = ("probabilities", "label")


def metadata(bundle: Bundle) -> dict[str, Any]:
    """The model metadata response."""
    n = len(bundle.classes)
    return {
        "name": bundle.bundle_id,
        "versions": [VERSION],
        "platform": "onnxruntime_scikit-learn",
        "inputs": [
            {"name": "depth", "datatype": "UINT16", "shape": [-1, -1, -1]},
            {"name": "intrinsics", "datatype": "FP64", "shape": [4]},
            {"name": "T_world_camera", "datatype": "FP64", "shape": [-1, 4, 4]},
            {"name": "T_world_gripper", "datatype": "FP64", "shape": [-1, 4, 4]},
        ],
        "outputs": [
            {"name": "probabilities", "datatype": "FP32", "shape": [n]},
            {"name": "label", "datatype": "BYTES", "shape": [1]},
        ],
        "parameters": {
            "classes": list(bundle.classes),
            "depth_datatypes": ["UINT16 (millimetres)", "FP32 (metres)"],
        },  # fmt: skip
    }


def check_model(bundle: Bundle, name: str, version: str | None) -> None:
    if name != bundle.bundle_id or version not in (None, VERSION):
        v = f" version {version}" if version else ""
        raise ModelNotFound(f"no model {name!r}{v} here; this service serves "
                            f"{bundle.bundle_id!r} version {VERSION}.")  # fmt: skip


def _tensor(spec: dict[str, Any], blob: memoryview, at: int) -> tuple[np.ndarray, int]:
    """One input tensor from its JSON spec (data inline, or the next binary_data_size bytes)."""
    name, dtype = spec.get("name"), spec.get("datatype")
    shape = spec.get("shape")
    if dtype not in DTYPES:
        raise InvalidRequest(f"input {name!r} has datatype {dtype!r}; use one of {list(DTYPES)}.")
    if not isinstance(shape, list) or not all(isinstance(d, int) and d >= 0 for d in shape):
        raise InvalidRequest(f"input {name!r} needs a shape of non-negative integers.")
    count = int(np.prod(shape, dtype=np.float64))
    size = (spec.get("parameters") or {}).get("binary_data_size")
    if size is not None:
        expected = count * np.dtype(DTYPES[dtype]).itemsize
        if not isinstance(size, int) or size != expected or at + size > len(blob):
            raise InvalidRequest(f"input {name!r} says binary_data_size {size}, its shape needs "
                                 f"{expected} bytes and {len(blob) - at} are left.")  # fmt: skip
        arr = np.frombuffer(blob[at : at + size], dtype=np.dtype(DTYPES[dtype]).newbyteorder("<"))
        return arr.reshape(shape), at + size
    data = spec.get("data")
    try:
        arr = np.asarray(data, dtype=DTYPES[dtype]).reshape(-1)
    except (TypeError, ValueError, OverflowError) as exc:
        raise InvalidRequest(f"input {name!r} has data that are not {dtype} numbers.") from exc
    if arr.size != count:
        raise InvalidRequest(
            f"input {name!r} holds {arr.size} values; shape {shape} needs {count}."
        )
    return arr.reshape(shape), at


def parse_request(
    body: bytes | bytearray, header_length: str | None
) -> tuple[dict[str, Any], dict]:
    """The request's JSON header and its input tensors by name."""
    try:
        n = len(body) if header_length is None else int(header_length)
    except ValueError as exc:
        raise InvalidRequest("Inference-Header-Content-Length is not a number.") from exc
    if not 0 <= n <= len(body):
        raise InvalidRequest(f"Inference-Header-Content-Length {n} is outside the body.")
    try:
        head = json.loads(body[:n])
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise InvalidRequest("the inference request is not a JSON object.") from exc
    if not isinstance(head, dict) or not isinstance(head.get("inputs"), list):
        raise InvalidRequest("the inference request needs a list of inputs.")
    blob, at, tensors = memoryview(body)[n:], 0, {}
    for spec in head["inputs"]:
        if not isinstance(spec, dict) or spec.get("name") not in INPUTS:
            raise InvalidRequest(f"inputs are {list(INPUTS)}; got {str(spec)[:80]}.")
        tensors[spec["name"]], at = _tensor(spec, blob, at)
    missing = [i for i in INPUTS if i not in tensors]
    if missing:
        raise InvalidRequest(f"the inference request lacks the inputs {missing}.")
    return head, tensors


def capture_of(tensors: dict[str, np.ndarray]) -> Capture:
    """The capture the tensors describe, validated as every capture is."""
    depth = tensors["depth"]
    if depth.ndim != 3:
        raise InvalidCapture(f"depth must be [N, H, W], got shape {list(depth.shape)}.")
    # uint16 millimetres are kept as they are (converted frame by frame when segmented).
    depth_m = depth if depth.dtype == np.uint16 else depth.astype(np.float32)
    k = np.asarray(tensors["intrinsics"], dtype=np.float64)
    if k.shape == (3, 3):
        k = np.array([k[0, 0], k[1, 1], k[0, 2], k[1, 2]])
    if k.shape != (4,):
        raise InvalidCapture("intrinsics must be [4] (fx, fy, cx, cy) or a [3, 3] K.")
    intrinsics = Intrinsics(fx=float(k[0]), fy=float(k[1]), cx=float(k[2]), cy=float(k[3]),
                            width=int(depth.shape[2]), height=int(depth.shape[1]))  # fmt: skip
    return validate_capture(depth_m, intrinsics, tensors["T_world_camera"],
                            tensors["T_world_gripper"])  # fmt: skip


def _bytes_element(text: str) -> bytes:
    raw = text.encode()
    return struct.pack("<I", len(raw)) + raw


def response(head: dict[str, Any], bundle: Bundle, probabilities: list[float], label: str,
             parameters: dict[str, Any]) -> tuple[bytes, int | None]:  # fmt: skip
    """The response body and, when any output travels as binary data, its JSON header length."""
    wanted = head.get("outputs") or [{"name": o} for o in OUTPUTS]
    binary_default = bool((head.get("parameters") or {}).get("binary_data_output", False))
    outputs, blobs = [], []
    for spec in wanted:
        name = spec.get("name") if isinstance(spec, dict) else None
        if name not in OUTPUTS:
            raise InvalidRequest(f"outputs are {list(OUTPUTS)}; got {str(spec)[:80]}.")
        binary = bool((spec.get("parameters") or {}).get("binary_data", binary_default))
        if name == "probabilities":
            out = {"name": name, "datatype": "FP32", "shape": [len(probabilities)]}
            raw = np.asarray(probabilities, dtype="<f4").tobytes()
            inline: list[Any] = [float(p) for p in probabilities]
        else:
            out = {"name": name, "datatype": "BYTES", "shape": [1]}
            raw, inline = _bytes_element(label), [label]
        if binary:
            out["parameters"] = {"binary_data_size": len(raw)}
            blobs.append(raw)
        else:
            out["data"] = inline
        outputs.append(out)
    body: dict[str, Any] = {"model_name": bundle.bundle_id, "model_version": VERSION,
                            "outputs": outputs, "parameters": parameters}  # fmt: skip
    if "id" in head:
        body["id"] = str(head["id"])
    text = json.dumps(body).encode()
    if not blobs:
        return text, None
    return text + b"".join(blobs), len(text)
