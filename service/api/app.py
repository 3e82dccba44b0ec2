"""The FastAPI application: routes, error mapping and the bundle's life cycle."""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Annotated, Any

import numpy as np
from fastapi import FastAPI, File, Form, Request, UploadFile
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException

from service.api.decode import (
    DepthPart,
    UnsupportedMedia,
    capture_from_wire,
    decode_points,
    region_from_meta,
)
from service.api.middleware import BodyLimitMiddleware, BodyTooLarge
from service.api.schemas import ClassifyMeta, ClassifyResponse, ErrorResponse, HealthResponse
from service.bundle import Bundle, load_bundle
from service.errors import BundleError, EmptyPointCloud, PipelineError
from service.pipeline.flow import Timings, cloud_feature, fuse_capture
from service.settings import Settings

log = logging.getLogger("service")
MAX_META_BYTES = 4 * 1024 * 1024

ERRORS: dict[int | str, dict[str, Any]] = {
    413: {"model": ErrorResponse, "description": "Body over the size cap."},
    415: {
        "model": ErrorResponse,
        "description": "Not multipart, or a depth part of no known format.",
    },
    422: {"model": ErrorResponse, "description": "Invalid content."},
    503: {"model": ErrorResponse, "description": "Not ready, or overloaded."},
}


class NotReady(Exception):
    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


class Overloaded(Exception):
    pass


def _error(status: int, code: str, message: str) -> JSONResponse:
    return JSONResponse(status_code=status, content={"code": code, "message": message})


def _validation_message(errors: list[Any]) -> str:
    parts = []
    for e in errors[:5]:
        loc = ".".join(str(x) for x in e.get("loc", ()) if x != "body")
        parts.append(f"{loc}: {e.get('msg', 'invalid')}" if loc else str(e.get("msg")))
    return "; ".join(parts) + "."


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the app; the bundle is loaded and verified when the app starts."""
    settings = settings or Settings()
    state: dict[str, Any] = {"bundle": None, "error": "the bundle is still loading."}
    slots = threading.BoundedSemaphore(settings.max_concurrent_requests)

    @asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        try:
            state["bundle"] = load_bundle(settings.bundle_dir, threads=settings.onnx_threads)
            state["error"] = None
            log.info("bundle %s loaded from %s", state["bundle"].bundle_id, settings.bundle_dir)
        except BundleError as exc:
            state["error"] = str(exc)
            log.error("bundle refused, the service stays unready: %s", exc)
        yield

    app = FastAPI(
        title="Hanging-garment classifier",
        version="1.0.0",
        description=(
            "Classifies a garment held hanging by a robot (pants, shorts, shirt, tshirt, towel) "
            "from the depth frames of one wrist turn, after Stria & Hlavac, IROS 2018."
        ),
        lifespan=lifespan,
    )
    app.add_middleware(
        BodyLimitMiddleware,
        max_body_bytes=settings.max_body_bytes,
        multipart_paths=("/v1/classify", "/v1/classify/points"),
    )

    def ready_bundle() -> Bundle:
        bundle = state["bundle"]
        if bundle is None:
            raise NotReady(state["error"])
        return bundle

    @app.exception_handler(NotReady)
    async def not_ready(_: Request, exc: NotReady) -> JSONResponse:
        return _error(503, "not_ready", f"the model is not ready: {exc.message}")

    @app.exception_handler(Overloaded)
    async def overloaded(_: Request, exc: Overloaded) -> JSONResponse:
        return _error(503, "overloaded", "every worker is busy; retry in a moment.")

    @app.exception_handler(UnsupportedMedia)
    async def unsupported(_: Request, exc: UnsupportedMedia) -> JSONResponse:
        return _error(415, exc.code, str(exc))

    @app.exception_handler(PipelineError)
    async def pipeline_error(_: Request, exc: PipelineError) -> JSONResponse:
        return _error(422, exc.code, str(exc))

    @app.exception_handler(RequestValidationError)
    async def request_invalid(_: Request, exc: RequestValidationError) -> JSONResponse:
        return _error(422, "invalid_request", _validation_message(list(exc.errors())))

    @app.exception_handler(StarletteHTTPException)
    async def http_error(_: Request, exc: StarletteHTTPException) -> JSONResponse:
        if isinstance(exc.__cause__, BodyTooLarge):
            return _error(413, "body_too_large", "the body is over the size limit.")
        if exc.status_code == 400:
            return _error(400, "malformed_body", f"the body could not be parsed: {exc.detail}")
        return _error(exc.status_code, f"http_{exc.status_code}", str(exc.detail))

    @app.exception_handler(Exception)
    async def internal(_: Request, exc: Exception) -> JSONResponse:
        log.exception("unhandled error")
        return _error(500, "internal_error", "the service failed unexpectedly; this is a bug.")

    @app.get("/v2/health/live", response_model=HealthResponse)
    def live() -> HealthResponse:
        return HealthResponse(status="live")

    @app.get("/v2/health/ready", response_model=HealthResponse, responses={503: ERRORS[503]})
    def ready() -> HealthResponse:
        bundle = ready_bundle()
        return HealthResponse(status="ready", detail=bundle.bundle_id)

    @app.get("/v1/model", responses={503: ERRORS[503]})
    def model() -> dict[str, Any]:
        """The bundle's manifest: classes, preprocessing, provenance and file hashes."""
        return ready_bundle().manifest

    @app.post("/v1/classify", response_model=ClassifyResponse, responses=ERRORS)
    def classify(
        meta: Annotated[
            str | UploadFile,
            Form(description="JSON object (a field or a file part); schema ClassifyMeta."),
        ],
        depth: Annotated[
            list[UploadFile],
            File(description="One .npy/.npz [N,H,W] stack, or N 16-bit PNG frames."),
        ],
    ) -> ClassifyResponse:
        """Classify the garment in one wrist turn of depth frames."""
        bundle = ready_bundle()
        if not slots.acquire(blocking=False):
            raise Overloaded
        try:
            return _classify(bundle, meta, depth)
        finally:
            slots.release()

    @app.post("/v1/classify/points", response_model=ClassifyResponse, responses=ERRORS)
    def classify_points(
        points: Annotated[
            UploadFile,
            File(
                description="A cloud fused elsewhere: .npy (M, 3) float metres, PLY or PCD, in "
                "a gravity-aligned frame (z up), e.g. the gripper's position with world axes."
            ),
        ],
    ) -> ClassifyResponse:
        """Classify a point cloud that was fused elsewhere."""
        bundle = ready_bundle()
        if not slots.acquire(blocking=False):
            raise Overloaded
        try:
            t0 = time.perf_counter()
            timings = Timings()
            cloud = decode_points(DepthPart(points.filename or "points", points.file.read()))
            if cloud.shape[0] < bundle.preprocessing.min_fused_points:
                raise EmptyPointCloud(
                    f"the cloud has {cloud.shape[0]} valid points; at least "
                    f"{bundle.preprocessing.min_fused_points} are needed."
                )
            timings.stage("decode", t0)
            return _answer(bundle, cloud, timings, t0)
        finally:
            slots.release()

    from service.api.openapi import document

    app.openapi_schema = None
    schema = document(app)
    app.openapi = lambda: schema  # type: ignore[method-assign]
    return app


def _classify(
    bundle: Bundle, meta_part: str | UploadFile, depth: list[UploadFile]
) -> ClassifyResponse:
    t0 = time.perf_counter()
    timings = Timings()
    meta_json = meta_part if isinstance(meta_part, str) else meta_part.file.read(MAX_META_BYTES + 1)
    if len(meta_json) > MAX_META_BYTES:
        raise _InvalidMeta(f"meta is over {MAX_META_BYTES} bytes.")
    try:
        meta = ClassifyMeta.model_validate(json.loads(meta_json))
    except json.JSONDecodeError as exc:
        raise _InvalidMeta(f"meta is not valid JSON: {exc.msg} at position {exc.pos}.") from exc
    except ValidationError as exc:
        raise _InvalidMeta("meta is invalid: " + _validation_message(exc.errors())) from exc
    parts = [DepthPart(filename=f.filename or "depth", data=f.file.read()) for f in depth]
    capture = capture_from_wire(meta, parts)
    region = region_from_meta(meta, bundle.preprocessing.region)
    timings.stage("decode", t0)
    points = fuse_capture(capture, bundle.preprocessing, region, timings)
    return _answer(bundle, points, timings, t0)


def _answer(bundle: Bundle, points: np.ndarray, timings: Timings, t0: float) -> ClassifyResponse:
    feature = cloud_feature(points, bundle.encoder, bundle.preprocessing, timings)
    t = time.perf_counter()
    proba = bundle.classifier.probabilities(feature[None])[0]
    timings.stage("classify", t)
    timings.ms["total"] = round((time.perf_counter() - t0) * 1000.0, 3)
    label = bundle.classes[int(np.argmax(proba))]
    return ClassifyResponse(
        label=label,
        probabilities={c: float(p) for c, p in zip(bundle.classes, proba, strict=True)},
        bundle_id=bundle.bundle_id,
        n_points_fused=int(points.shape[0]),
        timings_ms=timings.ms,
    )


class _InvalidMeta(PipelineError, ValueError):
    code = "invalid_meta"
