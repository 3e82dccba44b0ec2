"""What a route needs, as typed FastAPI dependencies: the loaded bundle and a worker slot."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, Request

from service.bundle import Bundle
from service.errors import NotReady, Overloaded


@dataclass
class ModelState:
    """The app's bundle (None until it is loaded and verified), why it is not ready, and the
    slots that bound how many requests run the pipeline at once."""

    slots: threading.BoundedSemaphore
    bundle: Bundle | None = None
    error: str = "the bundle is still loading."


def model_state(request: Request) -> ModelState:
    state: ModelState = request.app.state.model
    return state


def ready_bundle(state: Annotated[ModelState, Depends(model_state)]) -> Bundle:
    """The verified bundle, or 503 not_ready with the reason."""
    if state.bundle is None:
        raise NotReady(f"the model is not ready: {state.error}")
    return state.bundle


def worker_slot(state: Annotated[ModelState, Depends(model_state)]) -> Iterator[None]:
    """Hold one of the concurrency slots for the request, or 503 overloaded at once."""
    if not state.slots.acquire(blocking=False):
        raise Overloaded("every worker is busy; retry in a moment.")
    try:
        yield
    finally:
        state.slots.release()


ReadyBundle = Annotated[Bundle, Depends(ready_bundle)]
WorkerSlot = Annotated[None, Depends(worker_slot)]
