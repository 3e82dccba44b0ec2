"""The routes: health and model information, and the two classification routes."""

from __future__ import annotations

import time
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, File, Query, Request, Response, UploadFile
from fastapi.concurrency import run_in_threadpool
from pydantic import ValidationError

from service.api import inference_protocol as oip
from service.api.body import read_body
from service.api.decode import (
    DepthPart,
    capture_from_wire,
    decode_points,
    parse_meta,
    region_from_meta,
    validation_message,
)
from service.api.dependencies import (
    ClassifyMetaPart,
    DepthParts,
    ReadyBundle,
    WorkerSlot,
    read_parts,
    refinement,
)
from service.api.errors import MODEL_NOT_FOUND, RESPONSES
from service.api.metrics import Metrics
from service.api.schemas import ClassifyResponse, HealthResponse, InferParameters
from service.bundle import Bundle
from service.errors import EmptyPointCloud, InvalidRequest
from service.pipeline.flow import Timings, classify_cloud, fuse_capture

health_routes = APIRouter()
classify_routes = APIRouter()
inference_routes = APIRouter(tags=["Open Inference Protocol v2"])
NOT_READY: dict[int | str, dict[str, Any]] = {503: RESPONSES[503]}
MODEL_GET = {**NOT_READY, **MODEL_NOT_FOUND}
MODEL_POST = {**RESPONSES, **MODEL_NOT_FOUND}


@health_routes.get("/v2/health/live", response_model=HealthResponse)
def live() -> HealthResponse:
    return HealthResponse(status="live")


@health_routes.get("/v2/health/ready", response_model=HealthResponse, responses=NOT_READY)
def ready(bundle: ReadyBundle) -> HealthResponse:
    return HealthResponse(status="ready", detail=bundle.bundle_id)


@health_routes.get(
    "/metrics",
    response_class=Response,
    responses={
        200: {
            "content": {"text/plain": {"schema": {"type": "string"}}},
            "description": "Prometheus text exposition format.",
        }
    },  # fmt: skip
)
def metrics(request: Request) -> Response:
    """Prometheus metrics: requests, latencies per route and pipeline stage, the bundle."""
    m: Metrics = request.app.state.metrics
    return Response(m.exposition(), media_type=m.content_type)


@health_routes.get("/v1/model", responses=NOT_READY)
def model(bundle: ReadyBundle) -> dict[str, Any]:
    """The bundle's manifest: classes, preprocessing, provenance and file hashes."""
    return bundle.manifest


@classify_routes.post("/v1/classify", response_model=ClassifyResponse, responses=RESPONSES)
def classify(
    request: Request,
    bundle: ReadyBundle,
    _slot: WorkerSlot,
    meta: ClassifyMetaPart,
    depth: DepthParts,
) -> ClassifyResponse:
    """Classify the garment in one wrist turn of depth frames."""
    t0 = time.perf_counter()
    timings = Timings()
    raw, parts = read_parts(meta, depth)
    parsed = parse_meta(raw)
    capture = capture_from_wire(parsed, parts)
    region = region_from_meta(parsed.region, bundle.preprocessing.region)
    timings.stage("decode", t0)
    refine, report = refinement(request, parsed.refine_poses)
    points = fuse_capture(capture, bundle.preprocessing, region, timings, parsed.floor_z_m,
                          refine, report)  # fmt: skip
    answer = _answer(request, bundle, points, timings, t0, parsed.confidence_threshold)
    if refine is not None:
        answer.pose_refinement = report.to_dict()
    return answer


@classify_routes.post("/v1/classify/points", response_model=ClassifyResponse, responses=RESPONSES)
def classify_points(
    request: Request,
    bundle: ReadyBundle,
    _slot: WorkerSlot,
    points: Annotated[
        UploadFile,
        File(
            description="A cloud fused elsewhere: .npy (M, 3) float metres, PLY or PCD, in "
            "a gravity-aligned frame (z up), e.g. the gripper's position with world axes."
        ),
    ],
    confidence_threshold: Annotated[
        float | None,
        Query(ge=0.0, le=1.0, description="Abstain below this top probability (as in meta)."),
    ] = None,
) -> ClassifyResponse:
    """Classify a point cloud that was fused elsewhere."""
    t0 = time.perf_counter()
    timings = Timings()
    cloud = decode_points(DepthPart(points.filename or "points", points.file.read()))
    if cloud.shape[0] < bundle.preprocessing.min_fused_points:
        raise EmptyPointCloud(
            f"the cloud has {cloud.shape[0]} valid points; at least "
            f"{bundle.preprocessing.min_fused_points} are needed."
        )
    timings.stage("decode", t0)
    return _answer(request, bundle, cloud, timings, t0, confidence_threshold)


def _answer(
    request: Request,
    bundle: Bundle,
    points: np.ndarray,
    timings: Timings,
    t0: float,
    threshold: float | None,
) -> ClassifyResponse:
    prediction = classify_cloud(
        points, bundle.encoder, bundle.classifier, bundle.preprocessing, timings
    )
    timings.ms["total"] = round((time.perf_counter() - t0) * 1000.0, 3)
    abstained = threshold is not None and max(prediction.probabilities.values()) < threshold
    recorded: Metrics = request.app.state.metrics
    recorded.observe_stages(timings.ms)
    if abstained:
        recorded.abstained.inc()
    return ClassifyResponse(
        label=prediction.label,
        abstained=abstained,
        probabilities=prediction.probabilities,
        bundle_id=bundle.bundle_id,
        request_id=request.state.request_id,
        n_points_fused=prediction.n_points,
        timings_ms=timings.ms,
    )


@inference_routes.get("/v2")
def server_metadata(request: Request) -> dict[str, Any]:
    """The inference server's metadata (Open Inference Protocol v2)."""
    return {"name": "garment-classifier", "version": request.app.version,
            "extensions": ["binary_tensor_data"]}  # fmt: skip


@inference_routes.get("/v2/models/{name}", responses=MODEL_GET)
@inference_routes.get("/v2/models/{name}/versions/{version}", responses=MODEL_GET)
def model_metadata(bundle: ReadyBundle, name: str, version: str | None = None) -> dict[str, Any]:
    """The model's inputs, outputs and classes."""
    oip.check_model(bundle, name, version)
    return oip.metadata(bundle)


@inference_routes.get("/v2/models/{name}/ready", responses=MODEL_GET)
@inference_routes.get("/v2/models/{name}/versions/{version}/ready", responses=MODEL_GET)
def model_ready(bundle: ReadyBundle, name: str, version: str | None = None) -> dict[str, Any]:
    """200 once the model is loaded, verified and warmed up (503 before)."""
    oip.check_model(bundle, name, version)
    return {"name": bundle.bundle_id, "ready": True}


@inference_routes.post("/v2/models/{name}/infer", responses=MODEL_POST)
@inference_routes.post("/v2/models/{name}/versions/{version}/infer", responses=MODEL_POST)
async def infer(
    request: Request, bundle: ReadyBundle, _slot: WorkerSlot, name: str, version: str | None = None
) -> Response:
    """Classify one capture sent as tensors (JSON, or the binary tensor data extension)."""
    oip.check_model(bundle, name, version)
    body = await read_body(request)
    header_length = request.headers.get(oip.HEADER_LENGTH)
    return await run_in_threadpool(_infer, request, bundle, body, header_length)


def _infer(
    request: Request, bundle: Bundle, body: bytearray, header_length: str | None
) -> Response:
    t0 = time.perf_counter()
    timings = Timings()
    head, tensors = oip.parse_request(body, header_length)
    try:
        params = InferParameters.model_validate(head.get("parameters") or {})
    except ValidationError as exc:
        raise InvalidRequest("parameters: " + validation_message(list(exc.errors()))) from exc
    capture = oip.capture_of(tensors)
    timings.stage("decode", t0)
    refine, report = refinement(request, params.refine_poses)
    points = fuse_capture(capture, bundle.preprocessing, None, timings, params.floor_z_m,
                          refine, report)  # fmt: skip
    answer = _answer(request, bundle, points, timings, t0, params.confidence_threshold)
    extra = {"abstained": answer.abstained, "n_points_fused": answer.n_points_fused,
             "request_id": answer.request_id, "classes": list(bundle.classes)}  # fmt: skip
    if refine is not None:
        extra["pose_refinement_applied"] = report.applied
    probabilities = [answer.probabilities[c] for c in bundle.classes]
    content, n = oip.response(head, bundle, probabilities, answer.label, extra)
    if n is None:
        return Response(content, media_type="application/json")
    return Response(content, media_type="application/octet-stream",
                    headers={oip.HEADER_LENGTH: str(n)})  # fmt: skip
