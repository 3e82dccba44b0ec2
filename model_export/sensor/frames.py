"""The ideal depth of a capture's frames, cast only where the garment and gripper can change it.

The room (wall, floor, table) does not move. For a camera that does not move either, the room's
depth, labels, incidence and projector light are cast once per capture; each frame then casts
only the pixels inside the image bounding box of the garment and gripper, and tests for their
shadow only the room pixels whose projector ray can cross that box (and the garment and gripper
for the room's shadow only when a room mesh can meet their hull with the projector). The bounds
are exact for a pinhole camera and projector (a hit's pixel lies in the box of the projected
vertices), so the frames equal a cast of every pixel, which `full=True` does: the oracle of the
fast path. A moving camera ("arm" mount) recasts the room every frame and still crops the rest.
"""

from __future__ import annotations

import numpy as np

from model_export.sensor.scene import SceneRaycaster, _transform
from service.pipeline.capture import Intrinsics

# Pixels added around the projected box, against float error in the projection and the cast.
BOX_MARGIN_PX = 1
MIN_FRONT_DEPTH_M = 1e-6


def _extent_px(points_camera: np.ndarray, intr: Intrinsics) -> tuple[float, ...] | None:
    """(u_min, u_max, v_min, v_max) of the points' projections; None if one is not in front."""
    z = points_camera[:, 2]
    if z.min() <= MIN_FRONT_DEPTH_M:
        return None
    u = intr.fx * points_camera[:, 0] / z + intr.cx
    v = intr.fy * points_camera[:, 1] / z + intr.cy
    return float(u.min()), float(u.max()), float(v.min()), float(v.max())


def _span(lo: float, hi: float, size: int) -> slice:
    start = max(int(np.floor(lo)) - BOX_MARGIN_PX, 0)
    return slice(start, max(min(int(np.ceil(hi)) + BOX_MARGIN_PX + 1, size), start))


class FrameCaster:
    """Ideal depth, labels, incidence and projector light of one capture's frames."""

    def __init__(
        self,
        caster: SceneRaycaster,
        rays_camera: np.ndarray,
        intrinsics: Intrinsics,
        baseline_m: float,
        projector_shadow: bool,
        full: bool = False,
    ) -> None:
        self._caster, self._rays, self._intr = caster, rays_camera, intrinsics
        self._projector_camera = np.array([baseline_m, 0.0, 0.0])
        self._disparity_px_m = intrinsics.fx * baseline_m
        self._shadow, self._full = projector_shadow, full
        self._room_pose: np.ndarray | None = None
        self._room_frame: tuple[np.ndarray, ...] = ()
        self._columns = np.arange(intrinsics.width, dtype=np.float32)

    def _room(self, T_world_camera: np.ndarray):
        """Room-only first hits, their projector light and projector column; cached per pose."""
        if self._room_pose is not None and np.array_equal(self._room_pose, T_world_camera):
            return self._room_frame
        z_m, labels, cos = self._caster.cast_room(self._rays, T_world_camera)
        hit = np.isfinite(z_m)
        lit = np.ones(z_m.shape, dtype=bool)
        if self._shadow:
            points = self._rays[hit] * z_m[hit][:, None]
            lit[hit] = ~self._caster.room_shadows(self._projector_camera, points, T_world_camera)
        with np.errstate(divide="ignore"):
            # The projector sits baseline_m along camera x: same rows, columns shifted by parallax.
            u_projector = self._columns - self._disparity_px_m / z_m
        self._room_frame = (z_m, labels, cos, lit, hit & lit, u_projector)
        self._room_pose = None if self._full else T_world_camera.copy()
        return self._room_frame

    def _box(self, points_camera: np.ndarray) -> tuple[slice, slice, float, float]:
        """Rows and columns of the pixels the points' hull can cover, and its u extent."""
        ext = None if self._full else _extent_px(points_camera, self._intr)
        if ext is None:
            return slice(None), slice(None), -np.inf, np.inf
        rows = _span(ext[2], ext[3], self._intr.height)
        cols = _span(ext[0], ext[1], self._intr.width)
        return rows, cols, ext[0] - BOX_MARGIN_PX, ext[1] + BOX_MARGIN_PX

    def cast(
        self, T_world_camera: np.ndarray, T_world_gripper: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One frame: z_m (H, W) float32 metres (inf: no hit), labels (H, W) uint8,
        cos_incidence (H, W) float32, lit (H, W) bool (whether the projector reaches the hit)."""
        room_z, room_labels, room_cos, room_lit, room_lit_hit, u_projector = self._room(
            T_world_camera
        )
        z_m, labels, cos, lit = room_z.copy(), room_labels.copy(), room_cos.copy(), room_lit.copy()
        T_gripper_camera = np.linalg.inv(T_world_gripper) @ T_world_camera
        T_camera_gripper = np.linalg.inv(T_gripper_camera)
        held_camera = _transform(T_camera_gripper, self._caster.held_vertices_gripper_m)
        rows, cols, _, _ = self._box(held_camera)
        z_crop, rays_crop = z_m[rows, cols], self._rays[rows, cols]
        first = np.zeros(z_crop.shape, dtype=bool)
        if z_crop.size:
            t_m, held_labels, held_cos = self._caster.cast_held(rays_crop, T_gripper_camera)
            first = t_m < z_crop
            z_crop[first] = t_m[first]
            labels[rows, cols][first] = held_labels[first]
            cos[rows, cols][first] = held_cos[first]
        if not self._shadow:
            return z_m, labels, cos, lit
        caster, projector = self._caster, self._projector_camera
        if first.any():
            points = rays_crop[first] * z_crop[first][:, None]
            shadowed = caster.held_shadows(projector, points, T_gripper_camera)
            # The projector's rays to the garment and gripper stay inside this hull.
            hull_camera = np.vstack([held_camera, projector])
            if self._full or caster.room_may_shadow(hull_camera, T_world_camera):
                shadowed |= caster.room_shadows(projector, points, T_world_camera)
            lit[rows, cols][first] = ~shadowed
        # Room pixels the garment or gripper can shade: their projector column lies in its box.
        rows, _, u_lo, u_hi = self._box(held_camera - projector)
        band = room_lit_hit[rows] & (z_m[rows] >= room_z[rows])
        band &= (u_projector[rows] >= u_lo) & (u_projector[rows] <= u_hi)
        if band.any():
            points = self._rays[rows][band] * z_m[rows][band][:, None]
            lit[rows][band] = ~caster.held_shadows(projector, points, T_gripper_camera)
        return z_m, labels, cos, lit
