"""The capture: depth frames, intrinsics and poses of one wrist turn, validated."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.errors import InvalidCapture

RIGIDITY_TOL = 1e-4
MAX_FRAMES = 360
MAX_PIXELS = 1280 * 1024
MIN_SIDE_PX = 2
# Bounds that no depth camera in a robot cell comes near, so that no arithmetic overflows:
# focal lengths in pixels, the principal point at most one image size outside the image,
# poses within a kilometre of the world origin, depths beyond MAX_DEPTH_M taken as invalid.
MIN_FOCAL_PX = 1.0
MAX_FOCAL_PX = 1e5
MAX_TRANSLATION_M = 1000.0
MAX_DEPTH_M = 20.0


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of the depth camera, pixels."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def matrix(self) -> np.ndarray:
        """(3, 3) float64 camera matrix K."""
        return np.array(
            [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]], dtype=np.float64
        )


@dataclass(frozen=True)
class Capture:
    """One wrist turn in front of a depth camera.

    Attributes
    ----------
    depth : (N, H, W) float32 metres (0 or NaN marks an invalid pixel), or uint16 millimetres
        (REP 118 16UC1, 0 invalid) kept as the client sent them: half the memory, each frame
        converted when it is segmented (`frame_m`, the same bits as converting the stack).
    intrinsics : Intrinsics, with width == W and height == H.
    T_world_camera : (N, 4, 4) float64, maps optical camera-frame points to the world frame.
    T_world_gripper : (N, 4, 4) float64, maps gripper-frame points to the world frame (z up).
    """

    depth: np.ndarray
    intrinsics: Intrinsics
    T_world_camera: np.ndarray
    T_world_gripper: np.ndarray

    @property
    def n_frames(self) -> int:
        return int(self.depth.shape[0])

    @property
    def depth_m(self) -> np.ndarray:
        """(N, H, W) float32 metres: the stack itself, or a converted copy of millimetres."""
        return depth_mm_to_m(self.depth) if self.depth.dtype == np.uint16 else self.depth

    def frame_m(self, i: int) -> np.ndarray:
        """(H, W) float32 metres of frame i."""
        frame = self.depth[i]
        return depth_mm_to_m(frame) if frame.dtype == np.uint16 else frame


MM_TO_M = np.float32(0.001)


def depth_mm_to_m(depth_mm: np.ndarray) -> np.ndarray:
    """Convert uint16 millimetres (REP 118 16UC1) to float32 metres, 0 staying invalid.

    One pass: each value is cast to float32 (exactly) and multiplied in float32, the same bits
    as `depth_mm.astype(np.float32) * MM_TO_M` (tested on all 65,536 values)."""
    return np.multiply(depth_mm, MM_TO_M, dtype=np.float32)


# The largest millimetre value whose metres are within MAX_DEPTH_M (the conversion is
# monotonic), so that millimetres are checked as they are and give the bits metres would.
MAX_DEPTH_MM = int(
    np.flatnonzero(depth_mm_to_m(np.arange(65536, dtype=np.uint16)) <= MAX_DEPTH_M)[-1]
)


def check_rigid(T: np.ndarray, name: str) -> np.ndarray:
    """Return T as (N, 4, 4) float64 after checking every matrix is a finite rigid transform."""
    T = np.asarray(T, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise InvalidCapture(f"{name} must be 4x4 matrices, got shape {tuple(T.shape)}.")
    if not np.all(np.isfinite(T)):
        raise InvalidCapture(f"{name} contains NaN or infinite values.")
    if np.abs(T[:, :3, 3]).max(initial=0.0) > MAX_TRANSLATION_M:
        raise InvalidCapture(f"{name} places a frame more than {MAX_TRANSLATION_M:g} m away.")
    R = T[:, :3, :3]
    eye = np.einsum("nij,nkj->nik", R, R)
    orth_err = np.abs(eye - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R)
    bottom = np.abs(T[:, 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1)
    bad = np.flatnonzero(
        (orth_err > RIGIDITY_TOL) | (np.abs(det - 1.0) > RIGIDITY_TOL) | (bottom > 0)
    )
    if bad.size:
        raise InvalidCapture(
            f"{name}[{int(bad[0])}] is not a rigid transform (rotation must be orthonormal with "
            "determinant 1 and the last row must be 0 0 0 1)."
        )
    return T


def validate_capture(
    depth_m: np.ndarray,
    intrinsics: Intrinsics,
    T_world_camera: np.ndarray,
    T_world_gripper: np.ndarray,
) -> Capture:
    """Check shapes, counts, units and rigidity, and return a Capture.

    Parameters
    ----------
    depth_m : (N, H, W) float32 metres, or uint16 millimetres, kept as millimetres: every
        value is then finite and non-negative, and only depths beyond MAX_DEPTH_M (MAX_DEPTH_MM)
        need looking for (one pass instead of five; the same result once converted).
    intrinsics : Intrinsics matching H and W.
    T_world_camera : (4, 4) for a fixed camera, or (N, 4, 4).
    T_world_gripper : (N, 4, 4).
    """
    depth_m = np.asarray(depth_m)
    if depth_m.ndim != 3:
        raise InvalidCapture(f"depth must be a [N, H, W] stack, got {depth_m.ndim} dimensions.")
    n, h, w = depth_m.shape
    if n < 1:
        raise InvalidCapture("depth holds no frame.")
    if n > MAX_FRAMES:
        raise InvalidCapture(f"depth holds {n} frames; at most {MAX_FRAMES} are accepted.")
    if h * w > MAX_PIXELS or h < MIN_SIDE_PX or w < MIN_SIDE_PX:
        raise InvalidCapture(f"depth frames of {w}x{h} pixels are outside the accepted sizes.")
    millimetres = depth_m.dtype == np.uint16
    if depth_m.dtype != np.float32 and not millimetres:
        raise InvalidCapture(
            f"depth must be float32 metres or uint16 millimetres, got {depth_m.dtype}."
        )
    if (intrinsics.width, intrinsics.height) != (w, h):
        raise InvalidCapture(
            f"intrinsics say {intrinsics.width}x{intrinsics.height} but the frames are {w}x{h}."
        )
    if not (intrinsics.fx > 0 and intrinsics.fy > 0):
        raise InvalidCapture("intrinsics fx and fy must be positive.")
    if not all(np.isfinite([intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy])):
        raise InvalidCapture("intrinsics must be finite numbers.")
    if not all(MIN_FOCAL_PX <= f <= MAX_FOCAL_PX for f in (intrinsics.fx, intrinsics.fy)):
        raise InvalidCapture(
            f"intrinsics fx and fy must lie between {MIN_FOCAL_PX:g} and {MAX_FOCAL_PX:g} pixels."
        )
    if not (-w <= intrinsics.cx <= 2 * w and -h <= intrinsics.cy <= 2 * h):
        raise InvalidCapture(
            "the principal point (cx, cy) lies more than one image size outside the image."
        )
    T_c = np.asarray(T_world_camera, dtype=np.float64)
    if T_c.shape == (4, 4):
        T_c = np.broadcast_to(T_c, (n, 4, 4)).copy()
    T_c = check_rigid(T_c, "T_world_camera")
    T_g = check_rigid(T_world_gripper, "T_world_gripper")
    if T_c.shape[0] != n:
        raise InvalidCapture(f"T_world_camera holds {T_c.shape[0]} poses for {n} depth frames.")
    if T_g.shape[0] != n:
        raise InvalidCapture(f"T_world_gripper holds {T_g.shape[0]} poses for {n} depth frames.")
    if millimetres:
        if int(depth_m.max()) > MAX_DEPTH_MM:
            depth_m = np.where(depth_m <= MAX_DEPTH_MM, depth_m, np.uint16(0))
    else:
        valid = np.isfinite(depth_m) & (depth_m > 0) & (depth_m <= MAX_DEPTH_M)
        depth_m = np.where(valid, depth_m, np.float32(0.0))
    return Capture(
        depth=depth_m,
        intrinsics=intrinsics,
        T_world_camera=T_c,
        T_world_gripper=T_g,
    )
