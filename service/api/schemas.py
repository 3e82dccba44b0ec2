"""The wire contract: request metadata and response bodies, as pydantic models."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from service.errors import ERROR_CODES
from service.pipeline.segment import MAX_BOTTOM_M, MAX_RADIUS_M, MAX_TOP_M

Matrix4 = list[list[float]]


class IntrinsicsIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    fx: float = Field(gt=0, description="Focal length along x, pixels.")
    fy: float = Field(gt=0, description="Focal length along y, pixels.")
    cx: float = Field(description="Principal point x, pixels.")
    cy: float = Field(description="Principal point y, pixels.")
    width: int = Field(gt=0, le=4096, description="Image width, pixels.")
    height: int = Field(gt=0, le=4096, description="Image height, pixels.")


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
    depth_unit: Literal["mm", "m"] = Field(
        description="'mm': uint16 millimetres (16UC1); 'm': float32 metres (32FC1)."
    )
    T_world_camera: Matrix4 | list[Matrix4] = Field(
        description="One 4x4 row-major pose for a fixed camera, or one per frame."
    )
    T_world_gripper: list[Matrix4] = Field(description="One 4x4 row-major pose per frame.")
    region: RegionIn | None = None
    floor_z_m: float | None = Field(
        default=None,
        ge=-100.0,
        le=100.0,
        description="World height of the floor, metres, if known: nothing on or below it is "
        "fused. Without it the floor, table tops and walls inside the region are detected.",
    )


class ClassifyResponse(BaseModel):
    label: str = Field(description="The most probable class.")
    probabilities: dict[str, float] = Field(description="Probability per class, summing to 1.")
    bundle_id: str
    n_points_fused: int = Field(description="Surface points extracted from the TSDF.")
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
