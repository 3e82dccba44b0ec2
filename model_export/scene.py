"""The geometry a virtual depth camera sees: garment, gripper, wall, floor, table; ray casting.

Two ray-casting scenes are built once per capture: a static one in the world frame (wall, floor,
table) and a moving one in the gripper frame (garment and gripper, which turn with the wrist).
Every frame casts its camera rays into both, the rays moved into the gripper frame for the
second, so no acceleration structure is rebuilt per frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

LABEL_NONE = 0
LABEL_GARMENT = 1
LABEL_GRIPPER = 2
LABEL_WALL = 3
LABEL_FLOOR = 4
LABEL_TABLE = 5

# A ray from the projector that stops short of the point by more than this is occluded.
SHADOW_TOL_M = 0.005


@dataclass(frozen=True)
class SceneLayout:
    """The room around the robot, in the stage frame: wrist axis at x = y = 0, camera on +x.

    wall_behind_axis_m : distance of the wall behind the wrist axis, opposite the camera, metres.
    wall_yaw_rad : rotation of the wall about the vertical through its foot point.
    table : whether a table box stands to one side.
    table_y_m : signed lateral offset of the table's centre from the wrist axis, metres.
    table_x_m : offset of the table's centre towards the camera, metres.
    table_height_m, table_size_xy_m : table top height and footprint, metres.
    """

    wall_behind_axis_m: float = 1.0
    wall_yaw_rad: float = 0.0
    table: bool = True
    table_y_m: float = 0.85
    table_x_m: float = 0.2
    table_height_m: float = 0.75
    table_size_xy_m: tuple[float, float] = (0.8, 0.6)


def _box(size_xyz_m: tuple[float, float, float], centre_m: tuple[float, float, float]):
    mesh = o3d.geometry.TriangleMesh.create_box(*size_xyz_m)
    v = np.asarray(mesh.vertices) - 0.5 * np.asarray(size_xyz_m) + np.asarray(centre_m)
    return v, np.asarray(mesh.triangles)


def _cylinder(radius_m: float, z_bottom_m: float, z_top_m: float):
    mesh = o3d.geometry.TriangleMesh.create_cylinder(radius_m, z_top_m - z_bottom_m, 24, 1)
    v = np.asarray(mesh.vertices) + np.array([0.0, 0.0, 0.5 * (z_bottom_m + z_top_m)])
    return v, np.asarray(mesh.triangles)


def _merge(parts) -> tuple[np.ndarray, np.ndarray]:
    vertices, faces, offset = [], [], 0
    for v, f in parts:
        vertices.append(v)
        faces.append(f + offset)
        offset += len(v)
    return np.concatenate(vertices).astype(np.float32), np.concatenate(faces).astype(np.int32)


def gripper_mesh() -> tuple[np.ndarray, np.ndarray]:
    """A parallel-jaw gripper, wrist and forearm above the grasp point.

    Returns
    -------
    vertices_gripper_m : (V, 3) float32, metres, gripper frame (origin at the grasp point, z up;
        the fingers close along y and reach 3.5 cm below the grasp point).
    faces : (F, 3) int32.
    """
    return _merge(
        [
            _box((0.025, 0.012, 0.07), (0.0, 0.014, 0.0)),
            _box((0.025, 0.012, 0.07), (0.0, -0.014, 0.0)),
            _box((0.06, 0.09, 0.04), (0.0, 0.0, 0.055)),
            _cylinder(0.035, 0.075, 0.155),
            _cylinder(0.05, 0.155, 0.605),
        ]
    )


def _quad(corners_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return corners_m.astype(np.float32), np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32)


def room_meshes(layout: SceneLayout) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """Wall, floor (z = 0) and optional table as (label, vertices_stage_m, faces)."""
    c, s = np.cos(layout.wall_yaw_rad), np.sin(layout.wall_yaw_rad)
    foot = np.array([-layout.wall_behind_axis_m, 0.0])
    along = np.array([-s, c])  # the wall's horizontal direction, yawed from the y axis
    wall = []
    for a, z in ((-5.0, 0.0), (5.0, 0.0), (5.0, 4.0), (-5.0, 4.0)):
        xy = foot + a * along
        wall.append([xy[0], xy[1], z])
    floor = [[-8.0, -8.0, 0.0], [8.0, -8.0, 0.0], [8.0, 8.0, 0.0], [-8.0, 8.0, 0.0]]
    meshes = [(LABEL_WALL, *_quad(np.array(wall))), (LABEL_FLOOR, *_quad(np.array(floor)))]
    if layout.table:
        sx, sy = layout.table_size_xy_m
        h = layout.table_height_m
        v, f = _box((sx, sy, h), (layout.table_x_m, layout.table_y_m, 0.5 * h))
        meshes.append((LABEL_TABLE, v.astype(np.float32), f.astype(np.int32)))
    return meshes


def _transform(T_a_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    return points_b @ T_a_b[:3, :3].T + T_a_b[:3, 3]


class SceneRaycaster:
    """Casts camera rays into the static room and the turning garment-and-gripper."""

    def __init__(
        self,
        vertices_gripper_m: np.ndarray,
        faces: np.ndarray,
        layout: SceneLayout,
        T_world_stage: np.ndarray,
    ) -> None:
        self._static = o3d.t.geometry.RaycastingScene()
        self._moving = o3d.t.geometry.RaycastingScene()
        static = {
            self._add(self._static, _transform(T_world_stage, v), f): label
            for label, v, f in room_meshes(layout)
        }
        grip_v, grip_f = gripper_mesh()
        moving = {
            self._add(self._moving, vertices_gripper_m, faces): LABEL_GARMENT,
            self._add(self._moving, grip_v, grip_f): LABEL_GRIPPER,
        }
        self._static_labels = self._label_table(static)
        self._moving_labels = self._label_table(moving)

    @staticmethod
    def _label_table(labels_by_id: dict[int, int]) -> np.ndarray:
        """Lookup from geometry id to label; the last entry (LABEL_NONE) catches INVALID_ID."""
        table = np.zeros(max(labels_by_id) + 2, dtype=np.uint8)
        for gid, label in labels_by_id.items():
            table[gid] = label
        return table

    @staticmethod
    def _add(scene, vertices_m: np.ndarray, faces: np.ndarray) -> int:
        # add_triangles copies the buffers into the acceleration structure, so views suffice.
        v = o3d.core.Tensor.from_numpy(np.ascontiguousarray(vertices_m, dtype=np.float32))
        f = o3d.core.Tensor.from_numpy(np.ascontiguousarray(faces, dtype=np.uint32))
        return int(scene.add_triangles(v, f))

    @staticmethod
    def _cast(scene, origin: np.ndarray, dirs: np.ndarray, labels: np.ndarray | None = None):
        rays = np.empty(dirs.shape[:-1] + (6,), dtype=np.float32)
        rays[..., :3] = origin
        rays[..., 3:] = dirs
        hit = scene.cast_rays(o3d.core.Tensor.from_numpy(rays))
        t = hit["t_hit"].numpy()
        if labels is None:
            return t
        ids = hit["geometry_ids"].numpy()
        label = labels[np.minimum(ids, len(labels) - 1)]
        # Unnormalised: the caller divides by the ray length, which no rotation changes.
        cos = np.abs(np.einsum("...k,...k->...", hit["primitive_normals"].numpy(), dirs))
        return t, label, cos

    def _ray_length(self, rays_camera: np.ndarray) -> np.ndarray:
        if getattr(self, "_rays_id", None) is not rays_camera:
            self._rays_id = rays_camera
            self._rays_len = np.linalg.norm(rays_camera, axis=-1)
        return self._rays_len

    def cast(
        self, rays_camera: np.ndarray, T_world_camera: np.ndarray, T_world_gripper: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """First hits of one frame's camera rays.

        Parameters
        ----------
        rays_camera : (H, W, 3) float32, ray directions in the optical camera frame with z = 1.
        T_world_camera, T_world_gripper : (4, 4) float64 poses of this frame.

        Returns
        -------
        z_m : (H, W) float32, metres along the optical axis; inf where nothing is hit.
        labels : (H, W) uint8, LABEL_* of the surface hit.
        cos_incidence : (H, W) float32, |cos| of the angle between ray and surface normal.
        """
        T_gripper_camera = np.linalg.inv(T_world_gripper) @ T_world_camera
        # With z = 1 directions and rigid poses, the hit distance is the optical depth itself.
        t_s, lab_s, cos_s = self._cast(
            self._static,
            T_world_camera[:3, 3],
            rays_camera @ T_world_camera[:3, :3].T.astype(np.float32),
            self._static_labels,
        )
        t_m, lab_m, cos_m = self._cast(
            self._moving,
            T_gripper_camera[:3, 3],
            rays_camera @ T_gripper_camera[:3, :3].T.astype(np.float32),
            self._moving_labels,
        )
        moving_first = t_m < t_s
        z_m = np.where(moving_first, t_m, t_s).astype(np.float32)
        labels = np.where(moving_first, lab_m, lab_s)
        cos_incidence = np.where(moving_first, cos_m, cos_s) / self._ray_length(rays_camera)
        return z_m, labels, cos_incidence

    def visible_from(
        self, origin_world_m: np.ndarray, points_world_m: np.ndarray, T_world_gripper: np.ndarray
    ) -> np.ndarray:
        """(M,) bool: whether each of the (M, 3) world points is seen from origin_world_m."""
        dirs_world = (points_world_m - origin_world_m).astype(np.float32)
        t_s = self._cast(self._static, origin_world_m, dirs_world)
        T_gripper_world = np.linalg.inv(T_world_gripper)
        dirs_gripper = (dirs_world @ T_gripper_world[:3, :3].T).astype(np.float32)
        origin_gripper = _transform(T_gripper_world, origin_world_m[None])[0]
        t_m = self._cast(self._moving, origin_gripper, dirs_gripper)
        # t is in units of the full projector-to-point vector, so 1 is the point itself.
        length_m = np.sqrt(np.einsum("ij,ij->i", dirs_world, dirs_world))
        tol = SHADOW_TOL_M / np.maximum(length_m, 1e-6)
        return np.minimum(t_s, t_m) >= 1.0 - tol
