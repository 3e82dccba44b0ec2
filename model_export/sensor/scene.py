"""The geometry a virtual depth camera sees: garment, gripper, wall, floor, table; ray casting.

Two ray-casting scenes are built once per capture: the room in the world frame (wall, floor,
table) and the held scene in the gripper frame (garment and gripper, which turn with the wrist).
Camera rays are moved into either frame, so no acceleration structure is rebuilt per frame.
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
# Room meshes farther than this from every point of a hull are taken not to cross it.
CLEARANCE_M = 0.001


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


def _rays(T_scene_camera: np.ndarray, origin_camera, dirs_camera: np.ndarray) -> o3d.core.Tensor:
    """(..., 6) float32 rays in the scene frame from camera-frame origin(s) and directions.

    The rotation is written out element by element, so a pixel's ray does not depend on which
    other pixels are cast with it: a cropped cast reproduces the full cast exactly.
    """
    R = T_scene_camera[:3, :3].astype(np.float32)
    rays = np.empty(dirs_camera.shape[:-1] + (6,), dtype=np.float32)
    rays[..., :3] = _transform(T_scene_camera, np.asarray(origin_camera, dtype=np.float64))
    d0, d1, d2 = dirs_camera[..., 0], dirs_camera[..., 1], dirs_camera[..., 2]
    for k in range(3):
        rays[..., 3 + k] = d0 * R[k, 0] + d1 * R[k, 1] + d2 * R[k, 2]
    return o3d.core.Tensor.from_numpy(rays)


class SceneRaycaster:
    """Casts rays into the static room and the turning garment-and-gripper (the held scene).

    Every method takes its rays in the optical camera frame with the transform from that frame
    into the scene's own frame (world for the room, gripper for the held scene).
    """

    def __init__(
        self,
        vertices_gripper_m: np.ndarray,
        faces: np.ndarray,
        layout: SceneLayout,
        T_world_stage: np.ndarray,
    ) -> None:
        self._room = o3d.t.geometry.RaycastingScene()
        self._held = o3d.t.geometry.RaycastingScene()
        meshes = [(label, _transform(T_world_stage, v), f) for label, v, f in room_meshes(layout)]
        room = {self._add(self._room, v, f): label for label, v, f in meshes}
        self._room_vertices_world_m = [v for _, v, _ in meshes]
        grip_v, grip_f = gripper_mesh()
        held = {
            self._add(self._held, vertices_gripper_m, faces): LABEL_GARMENT,
            self._add(self._held, grip_v, grip_f): LABEL_GRIPPER,
        }
        self._room_labels = self._label_table(room)
        self._held_labels = self._label_table(held)
        self.held_vertices_gripper_m = np.concatenate(
            [np.asarray(vertices_gripper_m, dtype=np.float64), grip_v.astype(np.float64)]
        )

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
    def _cast(scene, labels, rays_camera: np.ndarray, T_scene_camera: np.ndarray):
        rays = _rays(T_scene_camera, np.zeros(3), rays_camera)
        hit = scene.cast_rays(rays)
        # With z = 1 directions and rigid poses, the hit distance is the optical depth itself.
        t = hit["t_hit"].numpy()
        label = labels[np.minimum(hit["geometry_ids"].numpy(), len(labels) - 1)]
        n, d = hit["primitive_normals"].numpy(), rays.numpy()[..., 3:]
        cos = np.abs(n[..., 0] * d[..., 0] + n[..., 1] * d[..., 1] + n[..., 2] * d[..., 2])
        x, y, z = rays_camera[..., 0], rays_camera[..., 1], rays_camera[..., 2]
        return t, label, cos / np.sqrt(x * x + y * y + z * z)

    def cast_room(self, rays_camera: np.ndarray, T_world_camera: np.ndarray):
        """First hits in the room; see `cast_held`."""
        return self._cast(self._room, self._room_labels, rays_camera, T_world_camera)

    def cast_held(
        self, rays_camera: np.ndarray, T_gripper_camera: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """First hits on the garment and the gripper.

        Parameters
        ----------
        rays_camera : (..., 3) float32, ray directions in the optical camera frame with z = 1.
        T_gripper_camera : (4, 4) float64 pose of the camera in the gripper frame.

        Returns
        -------
        z_m : (...) float32, metres along the optical axis; inf where nothing is hit.
        labels : (...) uint8, LABEL_* of the surface hit.
        cos_incidence : (...) float32, |cos| of the angle between ray and surface normal.
        """
        return self._cast(self._held, self._held_labels, rays_camera, T_gripper_camera)

    @staticmethod
    def _occluded(scene, origin_camera, points_camera: np.ndarray, T_scene_camera) -> np.ndarray:
        dirs = points_camera - np.asarray(origin_camera, dtype=np.float32)
        length_m = np.sqrt(dirs[:, 0] ** 2 + dirs[:, 1] ** 2 + dirs[:, 2] ** 2)
        # A blocker closer than SHADOW_TOL_M to the point does not count: the rays stop short.
        dirs *= (1.0 - SHADOW_TOL_M / np.maximum(length_m, 1e-6))[:, None]
        rays = _rays(T_scene_camera, origin_camera, dirs)
        return scene.test_occlusions(rays, tnear=0.0, tfar=1.0).numpy()

    def room_shadows(self, origin_camera, points_camera, T_world_camera) -> np.ndarray:
        """(M,) bool: whether the room hides any of the (M, 3) points from origin_camera."""
        return self._occluded(self._room, origin_camera, points_camera, T_world_camera)

    def room_may_shadow(self, points_camera: np.ndarray, T_world_camera: np.ndarray) -> bool:
        """Whether a room mesh can meet the convex hull of the (M, 3) points: False only when
        each mesh is a plane with all points on one side, or its bounding box is disjoint."""
        lo, hi = points_camera.min(axis=0), points_camera.max(axis=0)
        for vertices_world in self._room_vertices_world_m:
            v = _transform(np.linalg.inv(T_world_camera), vertices_world)
            if np.any(v.max(axis=0) < lo - CLEARANCE_M) or np.any(v.min(axis=0) > hi + CLEARANCE_M):
                continue
            normal = np.cross(v[1] - v[0], v[2] - v[0])
            normal /= np.linalg.norm(normal)
            if np.abs((v - v[0]) @ normal).max() < 1e-6:
                side = (points_camera - v[0]) @ normal
                if side.min() > CLEARANCE_M or side.max() < -CLEARANCE_M:
                    continue
            return True
        return False

    def held_shadows(self, origin_camera, points_camera, T_gripper_camera) -> np.ndarray:
        """(M,) bool: whether garment or gripper hide any (M, 3) points from origin_camera."""
        return self._occluded(self._held, origin_camera, points_camera, T_gripper_camera)
