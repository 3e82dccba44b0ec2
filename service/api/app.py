"""The FastAPI application: settings, the bundle's life cycle, middleware, errors and routes."""

from __future__ import annotations

import asyncio
import logging
import threading
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.concurrency import run_in_threadpool

from service.api import routes, sessions
from service.api.dependencies import ModelState
from service.api.errors import install_error_handlers
from service.api.metrics import Metrics
from service.api.middleware import BodyLimitMiddleware, RequestRecordMiddleware
from service.api.openapi import install_openapi
from service.api.uploads import write_uploads_in_place
from service.api.warm import release_start_up_pages, warm_full_size
from service.bundle import load_bundle
from service.errors import BundleError
from service.runtime import hold_blas_to_one_thread
from service.settings import Settings
from service.warmup import warm_up

log = logging.getLogger("service")

DESCRIPTION = (
    "Classifies a garment held hanging by a robot (pants, shorts, shirt, tshirt, towel) "
    "from the depth frames of one wrist turn, after Stria & Hlavac, IROS 2018."
)


async def _sweep_sessions(store: sessions.SessionStore, metrics: Metrics) -> None:
    while True:
        await asyncio.sleep(max(1.0, store.idle_s / 4.0))
        metrics.sessions_open.set(len(store))  # len() closes the idle ones first


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the app; the bundle is loaded and verified when the app starts."""
    settings = settings or Settings()
    hold_blas_to_one_thread()  # here, not in the lifespan: on the caller's (main) thread
    write_uploads_in_place(settings.upload_writes_in_place)  # a depth part's chunks, no hops
    state = ModelState(slots=threading.BoundedSemaphore(settings.max_concurrent_requests),
                       max_queued=settings.max_queued_requests,
                       queue_wait_s=settings.queue_wait_s)  # fmt: skip
    metrics = Metrics()

    @asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        try:
            bundle = load_bundle(settings.bundle_dir, threads=settings.onnx_threads)
        except BundleError as exc:
            state.error = exc.message
            log.error("bundle refused, the service stays unready: %s", exc.message)
        else:
            try:
                timings = warm_up(bundle)  # before ready: no robot pays for a cold start
                if settings.warm_up_full_size:  # a robot's size, on a request thread (api.warm)
                    await run_in_threadpool(warm_full_size, bundle,
                                            settings.release_start_up_pages)  # fmt: skip
                elif settings.release_start_up_pages:
                    release_start_up_pages()
                    timings = warm_up(bundle)  # what a request uses mapped again
            except Exception as exc:  # a bundle that cannot classify must not report ready
                state.error = f"the warm-up classification failed: {exc}"
                log.exception("warm-up failed, the service stays unready")
            else:
                state.bundle = bundle
                encoder_sha256 = bundle.manifest["files"]["encoder.onnx"]
                metrics.model.info({"bundle_id": bundle.bundle_id, "encoder_sha256": encoder_sha256,
                                    "classes": ",".join(bundle.classes)})  # fmt: skip
                log.info("bundle %s from %s loaded and warmed up (%s ms)", bundle.bundle_id,
                         settings.bundle_dir, timings.ms)  # fmt: skip
        # Idle sessions are closed on every session request, and by this sweep in between, so
        # that an abandoned session's frames do not stay in memory while only /v1/classify runs.
        sweeper = asyncio.create_task(_sweep_sessions(app.state.sessions, metrics))
        try:
            yield
        finally:
            sweeper.cancel()

    app = FastAPI(
        title="Hanging-garment classifier", version="1.0.0", description=DESCRIPTION,
        lifespan=lifespan,
    )  # fmt: skip
    app.state.model = state
    app.state.metrics = metrics
    app.state.refine_poses = settings.refine_poses
    app.state.sessions = sessions.SessionStore(
        settings.max_sessions, settings.session_idle_s, settings.session_max_bytes
    )
    app.add_middleware(
        BodyLimitMiddleware,
        max_body_bytes=settings.max_body_bytes,
        multipart_paths=("/v1/classify", "/v1/classify/points", r"/v1/sessions/[^/]+/frames"),
        body_timeout_s=settings.body_timeout_s,
    )
    # Outermost: refusals carry an id and are counted too.
    app.add_middleware(RequestRecordMiddleware, metrics=metrics)
    install_error_handlers(app)
    app.include_router(routes.health_routes)
    app.include_router(routes.classify_routes)
    app.include_router(sessions.session_routes)
    app.include_router(routes.inference_routes)
    install_openapi(app)
    return app
