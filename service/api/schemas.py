"""The wire contract: request metadata and response bodies, as pydantic models."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from service.errors import ERROR_CODES
from service.pipeline.capture import MAX_FOCAL_PX, MIN_FOCAL_PX, MIN_SIDE_PX
from service.pipeline.segment import MAX_BOTTOM_M, MAX_RADIUS_M, MAX_TOP_M

Matrix4 = list[list[float]]
# The ROS names of the two depth encodings (sensor_msgs/Image, REP 118) and ours.
DEPTH_UNITS = {"mm": "mm", "m": "m", "16UC1": "mm", "32FC1": "m"}


class PoseIn(BaseModel):
    """A pose as geometry_msgs/Pose has it: position and a unit quaternion, x y z w order."""

    model_config = ConfigDict(extra="forbid")

    position: list[float] = Field(min_length=3, max_length=3, description="x, y, z, metres.")
    orientation: list[float] = Field(
        min_length=4, max_length=4, description="Quaternion qx, qy, qz, qw (REP 103 order)."
    )


Pose = Matrix4 | PoseIn


class IntrinsicsIn(BaseModel):
    """Pinhole intrinsics: fx, fy, cx, cy, or a CameraInfo-style K (9 numbers, row-major)."""

    model_config = ConfigDict(extra="forbid")

    fx: float | None = Field(default=None, ge=MIN_FOCAL_PX, le=MAX_FOCAL_PX,
                             description="Focal length along x, pixels.")  # fmt: skip
    fy: float | None = Field(default=None, ge=MIN_FOCAL_PX, le=MAX_FOCAL_PX,
                             description="Focal length along y, pixels.")  # fmt: skip
    cx: float | None = Field(default=None, description="Principal point x, pixels.")
    cy: float | None = Field(default=None, description="Principal point y, pixels.")
    K: list[float] | None = Field(
        default=None,
        min_length=9,
        max_length=9,
        description="sensor_msgs/CameraInfo K, row-major [fx 0 cx; 0 fy cy; 0 0 1], instead of "
        "fx, fy, cx, cy.",
    )
    width: int = Field(ge=MIN_SIDE_PX, le=4096, description="Image width, pixels.")
    height: int = Field(ge=MIN_SIDE_PX, le=4096, description="Image height, pixels.")

    @model_validator(mode="after")
    def _one_form(self) -> IntrinsicsIn:
        named = [self.fx, self.fy, self.cx, self.cy]
        if self.K is None and any(v is None for v in named):
            raise ValueError("give fx, fy, cx and cy, or K")
        if self.K is not None:
            if any(v is not None for v in named):
                raise ValueError("give either fx, fy, cx, cy or K, not both")
            k = self.K
            if k[1] != 0 or k[3] != 0 or k[6] != 0 or k[7] != 0 or k[8] != 1:
                raise ValueError("K must be [fx, 0, cx, 0, fy, cy, 0, 0, 1] (no skew)")
            if not all(MIN_FOCAL_PX <= f <= MAX_FOCAL_PX for f in (k[0], k[4])):
                raise ValueError(f"K's fx and fy must lie in [{MIN_FOCAL_PX:g}, {MAX_FOCAL_PX:g}]")
        return self

    def pinhole(self) -> tuple[float, float, float, float]:
        """fx, fy, cx, cy in pixels, from whichever form was given."""
        if self.K is not None:
            return self.K[0], self.K[4], self.K[2], self.K[5]
        assert self.fx and self.fy and self.cx is not None and self.cy is not None
        return self.fx, self.fy, self.cx, self.cy


class RegionIn(BaseModel):
    """A vertical cylinder under the gripper minus a ball around it (metres, world frame)."""

    model_config = ConfigDict(extra="forbid")

    radius_m: float | None = Field(
        default=None, gt=0, le=MAX_RADIUS_M, description="Cylinder radius."
    )
    top_m: float | None = Field(
        default=None,
        ge=-MAX_BOTTOM_M,
        le=MAX_TOP_M,
        description="How far the cylinder reaches above the gripper.",
    )
    bottom_m: float | None = Field(
        default=None,
        gt=0,
        le=MAX_BOTTOM_M,
        description="How far the cylinder reaches below the gripper.",
    )
    gripper_ball_radius_m: float | None = Field(
        default=None, ge=0, le=MAX_RADIUS_M, description="Ball around the gripper that is cut away."
    )


class ClassifyMeta(BaseModel):
    """The `meta` part of POST /v1/classify."""

    model_config = ConfigDict(extra="forbid")

    intrinsics: IntrinsicsIn
    depth_unit: Literal["mm", "m", "16UC1", "32FC1"] = Field(
        description="'mm' or '16UC1': uint16 millimetres; 'm' or '32FC1': float32 metres."
    )
    T_world_camera: Pose | list[Pose] = Field(
        description="One pose for a fixed camera, or one per frame: a 4x4 row-major matrix or "
        "{position, orientation} (quaternion x y z w)."
    )
    T_world_gripper: list[Pose] = Field(
        description="One pose per frame: a 4x4 row-major matrix or {position, orientation}."
    )
    region: RegionIn | None = None
    floor_z_m: float | None = Field(
        default=None,
        ge=-100.0,
        le=100.0,
        description="World height of the floor, metres, if known: nothing on or below it is "
        "fused. Without it the floor, table tops and walls inside the region are detected.",
    )
    confidence_threshold: float | None = Field(
        default=None,
        ge=0.0,
        le=1.0,
        description="Abstain below this top probability: the answer keeps its label and "
        "probabilities and says abstained=true. Off when absent. README: accuracy-coverage curve.",
    )
    refine_poses: bool | None = Field(
        default=None,
        description="Fit one correction of the camera pose that brings the views into "
        "agreement (a hand-eye calibration error) before fusion; the answer's pose_refinement "
        "says whether it was applied. Absent: the service's default (GARMENT_REFINE_POSES).",
    )


class InferParameters(BaseModel):
    """The inference protocol request's parameters (as in ClassifyMeta)."""

    model_config = ConfigDict(extra="ignore")

    confidence_threshold: float | None = Field(default=None, ge=0.0, le=1.0)
    floor_z_m: float | None = Field(default=None, ge=-100.0, le=100.0)
    refine_poses: bool | None = None


class ClassifyResponse(BaseModel):
    label: str = Field(description="The most probable class.")
    abstained: bool = Field(
        default=False,
        description="True when the request set a confidence_threshold and the top probability "
        "is below it: treat the garment as unknown (look again, or set it aside).",
    )
    probabilities: dict[str, float] = Field(description="Probability per class, summing to 1.")
    bundle_id: str
    request_id: str = Field(
        description="This request's id: the client's X-Request-ID, or one made for it; the "
        "X-Request-ID response header and the service's log line carry it too."
    )
    n_points_fused: int = Field(description="Surface points extracted from the TSDF.")
    pose_refinement: dict[str, Any] | None = Field(
        default=None,
        description="With refine_poses: applied (bool), reason, the correction's translation_m "
        "and rotation_deg, the views' residual before and after (m), the views used, the views "
        "whose swing was fitted (swing_views, swing_mean_deg), and resegmented (bool: the "
        "capture segmented again at the corrected poses).",
    )
    timings_ms: dict[str, float] = Field(description="Milliseconds per pipeline stage.")


class ErrorResponse(BaseModel):
    code: str = Field(
        description="Stable machine-readable error code (service.errors).",
        json_schema_extra={"enum": list(ERROR_CODES)},
    )
    message: str = Field(description="A human sentence saying what was wrong.")


class HealthResponse(BaseModel):
    status: str
    detail: str | None = None


class SessionOpen(BaseModel):
    """The body of POST /v1/sessions: what stays the same for every frame of the turn."""

    model_config = ConfigDict(extra="forbid")

    intrinsics: IntrinsicsIn
    depth_unit: Literal["mm", "m", "16UC1", "32FC1"] = Field(
        description="'mm' or '16UC1': uint16 millimetres; 'm' or '32FC1': float32 metres."
    )
    T_world_camera: Pose | None = Field(
        default=None,
        description="A fixed camera's pose. Leave it out when the camera moves, and send "
        "T_world_camera with every batch of frames instead.",
    )
    region: RegionIn | None = None
    floor_z_m: float | None = Field(default=None, ge=-100.0, le=100.0,
                                    description="As in ClassifyMeta.")  # fmt: skip
    confidence_threshold: float | None = Field(default=None, ge=0.0, le=1.0,
                                               description="As in ClassifyMeta.")  # fmt: skip
    refine_poses: bool | None = Field(default=None, description="As in ClassifyMeta.")


class SessionFrames(BaseModel):
    """The `meta` part of POST /v1/sessions/{session_id}/frames: the batch's poses."""

    model_config = ConfigDict(extra="forbid")

    T_world_gripper: list[Pose] = Field(
        min_length=1, description="One pose per frame of the batch, in the order of the frames."
    )
    T_world_camera: list[Pose] | None = Field(
        default=None,
        description="One pose per frame, when the session was opened without a fixed camera.",
    )


class SessionInfo(BaseModel):
    session_id: str
    n_views: int = Field(description="Frames received so far.")
    turn_deg: float = Field(description="Degrees of the wrist's circle the views cover.")
    held_bytes: int = Field(description="Memory the session's segmented frames take.")
    max_bytes: int = Field(description="The session's memory cap (413 session_full past it).")
    idle_timeout_s: float = Field(description="The session closes after this long unused.")


class SessionAnswer(BaseModel):
    session_id: str
    label: str | None = Field(
        description="The most probable class so far; null while the views hold too few points."
    )
    abstained: bool = False
    probabilities: dict[str, float] | None = Field(
        description="Probability per class so far, summing to 1 (null with label)."
    )
    settled: bool = Field(
        description="True once the bundle's stopping rule says more views are unlikely to "
        "change the label: the robot may stop turning (GET /v1/model: stopping_rule)."
    )
    n_views: int = Field(description="Frames received so far, this batch's included.")
    turn_deg: float = Field(description="Degrees of the wrist's circle the views cover.")
    n_points_fused: int = Field(description="Surface points of the cloud fused so far.")
    note: str | None = Field(default=None, description="Why there is no label yet.")
    pose_refinement: dict[str, Any] | None = Field(default=None, description="As in /v1/classify.")
    bundle_id: str
    request_id: str
    timings_ms: dict[str, float]
