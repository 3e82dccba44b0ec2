"""The capture as a robot uploads it to ``POST /v1/classify``: meta.json plus a depth file or PNGs.

Layout of the folder:
- ``meta.json``: {"intrinsics": {fx, fy, cx, cy, width, height}, "depth_unit": "mm" | "m",
  "T_world_camera": one 4x4 (fixed camera) or a list of N, "T_world_gripper": a list of N},
  matrices as row-major nested lists;
- ``depth.npz`` (key ``depth``) or ``depth.npy``: [N, H, W], uint16 millimetres or float32 metres;
  or ``depth_000.png`` ...: N 16-bit PNG frames, millimetres.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image

from service.api.decode import DepthPart, capture_from_wire, parse_meta
from service.pipeline.capture import Capture

FORMATS = ("npz", "npy", "png")
UINT16_MAX_MM = 65535


def depth_m_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """(N, H, W) float32 metres to uint16 millimetres; missing or beyond 65.535 m becomes 0."""
    depth_mm = np.rint(np.nan_to_num(depth_m, nan=0.0) * 1000.0)
    depth_mm[(depth_mm < 0) | (depth_mm > UINT16_MAX_MM)] = 0
    return depth_mm.astype(np.uint16)


def write_wire(capture: Capture, out_dir: Path, fmt: str = "npz", depth_unit: str = "mm") -> Path:
    """Write the capture as a robot would upload it; returns out_dir.

    Parameters
    ----------
    capture : depth (N, H, W) float32 metres and its poses.
    out_dir : folder, created if missing.
    fmt : "npz", "npy" or "png" (png frames hold millimetres only).
    depth_unit : "mm" (uint16, 0 = missing) or "m" (float32).
    """
    if fmt not in FORMATS:
        raise ValueError(f"fmt must be one of {FORMATS}, got {fmt!r}.")
    if depth_unit not in ("mm", "m"):
        raise ValueError(f"depth_unit must be 'mm' or 'm', got {depth_unit!r}.")
    if fmt == "png" and depth_unit != "mm":
        raise ValueError("16-bit PNG frames hold millimetres; use depth_unit='mm'.")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    T_c = capture.T_world_camera
    fixed = bool(np.all(T_c == T_c[0]))
    k = capture.intrinsics
    meta = {
        "intrinsics": {
            "fx": k.fx,
            "fy": k.fy,
            "cx": k.cx,
            "cy": k.cy,
            "width": k.width,
            "height": k.height,
        },
        "depth_unit": depth_unit,
        "T_world_camera": (T_c[0] if fixed else T_c).tolist(),
        "T_world_gripper": capture.T_world_gripper.tolist(),
    }
    (out_dir / "meta.json").write_text(json.dumps(meta, indent=1))
    depth = depth_m_to_mm(capture.depth_m) if depth_unit == "mm" else capture.depth_m
    if fmt == "npz":
        np.savez_compressed(out_dir / "depth.npz", depth=depth)
    elif fmt == "npy":
        np.save(out_dir / "depth.npy", depth)
    else:
        for i, frame_mm in enumerate(depth):
            Image.fromarray(frame_mm).save(out_dir / f"depth_{i:03d}.png")
    return out_dir


def read_wire(out_dir: Path) -> Capture:
    """Read a folder written by `write_wire` back into a validated Capture (depth in metres),
    through the service's own decoders."""
    out_dir = Path(out_dir)
    meta = parse_meta((out_dir / "meta.json").read_bytes())
    files = [out_dir / "depth.npz", out_dir / "depth.npy"]
    found = [f for f in files if f.exists()] or sorted(out_dir.glob("depth_*.png"))
    parts = [DepthPart(filename=f.name, data=f.read_bytes()) for f in found]
    return capture_from_wire(meta, parts)
