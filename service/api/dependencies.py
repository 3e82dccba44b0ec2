"""What a route needs, as typed FastAPI dependencies: the loaded bundle and a worker slot."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Annotated, Any

from fastapi import Depends, File, Form, Request, UploadFile

from service.api.decode import MAX_META_BYTES, DepthPart, spooled_contents
from service.bundle import Bundle
from service.errors import NotReady, Overloaded
from service.pipeline.refine import RefineReport, RefineSettings


@dataclass
class ModelState:
    """The app's bundle (None until it is loaded and verified), why it is not ready, and the
    slots that bound how many requests run the pipeline at once."""

    slots: threading.BoundedSemaphore
    bundle: Bundle | None = None
    error: str = "the bundle is still loading."
    # A short bounded queue in front of the slots: at most `max_queued` requests wait, each for
    # at most `queue_wait_s`; past either, 503 overloaded.
    max_queued: int = 0
    queue_wait_s: float = 0.0
    queued: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def acquire(self) -> bool:
        """Take a slot now, or wait in the queue for one; False when the queue is full or the
        wait runs out."""
        if self.slots.acquire(blocking=False):
            return True
        with self.lock:
            if self.queued >= self.max_queued:
                return False
            self.queued += 1
        try:
            return self.slots.acquire(timeout=self.queue_wait_s)
        finally:
            with self.lock:
                self.queued -= 1


def model_state(request: Request) -> ModelState:
    state: ModelState = request.app.state.model
    return state


def ready_bundle(state: Annotated[ModelState, Depends(model_state)]) -> Bundle:
    """The verified bundle, or 503 not_ready with the reason."""
    if state.bundle is None:
        raise NotReady(f"the model is not ready: {state.error}")
    return state.bundle


def worker_slot(state: Annotated[ModelState, Depends(model_state)]) -> Iterator[None]:
    """Hold one of the concurrency slots for the request, after a short bounded wait, or 503
    overloaded."""
    if not state.acquire():
        raise Overloaded("every worker is busy and the queue is full; retry in a moment.")
    try:
        yield
    finally:
        state.slots.release()


ReadyBundle = Annotated[Bundle, Depends(ready_bundle)]
WorkerSlot = Annotated[None, Depends(worker_slot)]


def _json_part(schema: str) -> Any:
    return Form(description=f"JSON object (a field or a file part); schema {schema}.")


# The multipart parts of the routes that take depth frames: a JSON `meta` and the `depth`.
ClassifyMetaPart = Annotated[str | UploadFile, _json_part("ClassifyMeta")]
SessionFramesPart = Annotated[str | UploadFile, _json_part("SessionFrames")]
DepthParts = Annotated[
    list[UploadFile], File(description="One .npy/.npz [N,H,W] stack, or N 16-bit PNG frames.")
]


def read_parts(
    meta: str | UploadFile, depth: list[UploadFile]
) -> tuple[str | bytes, list[DepthPart]]:
    """The meta text (at most one byte past its cap, for the decoder to refuse) and the
    depth parts' contents (a part spooled to disk mapped, `decode.spooled_contents`)."""
    raw = meta if isinstance(meta, str) else meta.file.read(MAX_META_BYTES + 1)
    return raw, [DepthPart(f.filename or "depth", spooled_contents(f.file)) for f in depth]


def refinement(request: Request, asked: bool | None) -> tuple[RefineSettings | None, RefineReport]:
    """Pose refinement's settings when the request asks for it (or, silent, when the service's
    default is on), else None; and the report it fills."""
    on = bool(request.app.state.refine_poses) if asked is None else asked
    return (RefineSettings() if on else None), RefineReport()
