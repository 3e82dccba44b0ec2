"""Sessions: an answer while the wrist is still turning.

    POST   /v1/sessions                     open one (intrinsics, camera pose, region)
    POST   /v1/sessions/{session_id}/frames add frames with their gripper poses; the answer so far
    GET    /v1/sessions/{session_id}        how many frames it holds
    DELETE /v1/sessions/{session_id}        close it

State is bounded: at most `max_sessions` open (503 too_many_sessions past it), each closed
after `session_idle_s` without a request (404 session_not_found afterwards), each holding at
most `session_max_bytes` of segmented frames (413 session_full; the frames already held stay
and keep being answered). A session's frames are added one request at a time (409
session_busy otherwise), so their order, and so the TSDF, is the order they were sent in.
"""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from fastapi import APIRouter, Request, UploadFile

from service.api.decode import (
    capture_from_parts,
    intrinsics_from_wire,
    parse_frames_meta,
    region_from_meta,
)
from service.api.dependencies import (
    DepthParts,
    ReadyBundle,
    SessionFramesPart,
    WorkerSlot,
    read_parts,
    refinement,
)
from service.api.errors import RESPONSES
from service.api.metrics import Metrics
from service.api.schemas import (
    ErrorResponse,
    SessionAnswer,
    SessionInfo,
    SessionOpen,
)
from service.bundle import Bundle
from service.errors import (
    EmptyPointCloud,
    EmptyRegion,
    InvalidMeta,
    SessionBusy,
    SessionFull,
    SessionNotFound,
    TooManySessions,
)
from service.pipeline.flow import Timings, classify_cloud
from service.pipeline.session import PartialCapture, StoppingRule, added_bytes

session_routes = APIRouter(tags=["Sessions"])
SESSION_RESPONSES: dict[int | str, dict[str, Any]] = {
    **RESPONSES,
    404: {"model": ErrorResponse, "description": "No open session has this id."},
    409: {"model": ErrorResponse, "description": "Another request is adding frames to it."},
    413: {"model": ErrorResponse, "description": "Body over the size cap, or session full."},
}


@dataclass
class Session:
    session_id: str
    spec: SessionOpen
    partial: PartialCapture
    last_used: float
    busy: threading.Lock = field(default_factory=threading.Lock)


class SessionStore:
    """The open sessions, their caps and idle timeout; thread-safe."""

    def __init__(self, max_sessions: int, idle_s: float, max_bytes: int,
                 clock: Callable[[], float] = time.monotonic) -> None:  # fmt: skip
        self.max_sessions, self.idle_s, self.max_bytes = max_sessions, idle_s, max_bytes
        self.clock = clock
        self._sessions: dict[str, Session] = {}
        self._lock = threading.Lock()

    def _sweep(self) -> None:
        now = self.clock()
        for sid in [s for s, v in self._sessions.items() if now - v.last_used > self.idle_s]:
            if not self._sessions[sid].busy.locked():
                del self._sessions[sid]

    def __len__(self) -> int:
        with self._lock:
            self._sweep()
            return len(self._sessions)

    def open(self, spec: SessionOpen, partial: PartialCapture) -> Session:
        with self._lock:
            self._sweep()
            if len(self._sessions) >= self.max_sessions:
                raise TooManySessions(
                    f"{self.max_sessions} sessions are open, the most this service holds; close "
                    f"one (DELETE) or retry once one has been idle for {self.idle_s:g} s."
                )
            session = Session(uuid.uuid4().hex, spec, partial, self.clock())
            self._sessions[session.session_id] = session
            return session

    def get(self, session_id: str) -> Session:
        with self._lock:
            self._sweep()
            session = self._sessions.get(session_id)
            if session is None:
                raise SessionNotFound(
                    f"no open session has the id {session_id[:64]!r}: it was never opened, was "
                    f"closed, or was idle for more than {self.idle_s:g} s."
                )
            session.last_used = self.clock()
            return session

    def touch(self, session: Session) -> None:
        with self._lock:
            session.last_used = self.clock()

    def close(self, session_id: str) -> Session:
        session = self.get(session_id)
        with self._lock:
            self._sessions.pop(session_id, None)
        return session


def _info(store: SessionStore, session: Session) -> SessionInfo:
    p = session.partial
    return SessionInfo(session_id=session.session_id, n_views=p.n_views,
                       turn_deg=p.turn_deg, held_bytes=p.nbytes,
                       max_bytes=store.max_bytes, idle_timeout_s=store.idle_s)  # fmt: skip


def _store(request: Request) -> SessionStore:
    store: SessionStore = request.app.state.sessions
    return store


def _count(request: Request) -> None:
    recorded: Metrics = request.app.state.metrics
    recorded.sessions_open.set(len(_store(request)))


@session_routes.post("/v1/sessions", status_code=201, response_model=SessionInfo,
                     responses=SESSION_RESPONSES)  # fmt: skip
def open_session(request: Request, bundle: ReadyBundle, spec: SessionOpen) -> SessionInfo:
    """Open a session for one wrist turn: the camera, the region and the threshold."""
    region = region_from_meta(spec.region, bundle.preprocessing.region)
    partial = PartialCapture(intrinsics_from_wire(spec.intrinsics), bundle.preprocessing, region,
                             spec.floor_z_m)  # fmt: skip
    store = _store(request)
    session = store.open(spec, partial)
    _count(request)
    return _info(store, session)


@session_routes.get("/v1/sessions/{session_id}", response_model=SessionInfo,
                    responses=SESSION_RESPONSES)  # fmt: skip
def session_info(request: Request, session_id: str) -> SessionInfo:
    """How many frames an open session holds, and how much of the turn they cover."""
    store = _store(request)
    return _info(store, store.get(session_id))


@session_routes.delete("/v1/sessions/{session_id}", response_model=SessionInfo,
                       responses=SESSION_RESPONSES)  # fmt: skip
def close_session(request: Request, session_id: str) -> SessionInfo:
    """Close a session; its frames are dropped. The answer is its last state."""
    store = _store(request)
    info = _info(store, store.close(session_id))
    _count(request)
    return info


@session_routes.post("/v1/sessions/{session_id}/frames", response_model=SessionAnswer,
                     responses=SESSION_RESPONSES)  # fmt: skip
def add_frames(
    request: Request,
    bundle: ReadyBundle,
    _slot: WorkerSlot,
    session_id: str,
    meta: SessionFramesPart,
    depth: DepthParts,
) -> SessionAnswer:
    """Add one or more frames of the turn; the answer is the class of every frame so far."""
    store = _store(request)
    session = store.get(session_id)
    if not session.busy.acquire(blocking=False):
        raise SessionBusy("another request is adding frames to this session; send them in turn.")
    try:
        return _add(request, bundle, store, session, meta, depth)
    finally:
        session.busy.release()
        store.touch(session)


def _add(
    request: Request,
    bundle: Bundle,
    store: SessionStore,
    session: Session,
    meta: str | UploadFile,
    depth: list[UploadFile],
) -> SessionAnswer:
    t0 = time.perf_counter()
    timings = Timings()
    raw, parts = read_parts(meta, depth)
    frames = parse_frames_meta(raw)
    spec = session.spec
    if (frames.T_world_camera is None) == (spec.T_world_camera is None):
        raise InvalidMeta(
            "send T_world_camera with the frames if and only if the session was opened "
            "without a fixed camera pose."
        )
    T_world_camera = spec.T_world_camera if frames.T_world_camera is None else frames.T_world_camera
    capture = capture_from_parts(spec.intrinsics, spec.depth_unit, T_world_camera,
                                 frames.T_world_gripper, parts)  # fmt: skip
    timings.stage("decode", t0)
    partial = session.partial
    crops = partial.segment(capture, timings)
    more = added_bytes(crops, capture.n_frames)
    if partial.nbytes + more > store.max_bytes:
        raise SessionFull(
            f"these {capture.n_frames} frames would take the session to {partial.nbytes + more} "
            f"bytes, past its cap of {store.max_bytes}; it keeps the {partial.n_views} it holds."
        )
    partial.extend(capture, crops)
    common: dict[str, Any] = {"session_id": session.session_id, "n_views": partial.n_views,
              "turn_deg": partial.turn_deg, "bundle_id": bundle.bundle_id,
              "request_id": request.state.request_id}  # fmt: skip
    refine, report = refinement(request, spec.refine_poses)
    try:
        points = partial.fuse(timings, refine, report)
    except (EmptyRegion, EmptyPointCloud) as exc:
        timings.ms["total"] = round((time.perf_counter() - t0) * 1000.0, 3)
        if refine is not None:
            common["pose_refinement"] = report.to_dict()
        return SessionAnswer(label=None, probabilities=None, settled=False, n_points_fused=0,
                             note=exc.message, timings_ms=timings.ms, **common)  # fmt: skip
    prediction = classify_cloud(
        points, bundle.encoder, bundle.classifier, bundle.preprocessing, timings
    )
    timings.ms["total"] = round((time.perf_counter() - t0) * 1000.0, 3)
    if refine is not None:
        common["pose_refinement"] = report.to_dict()
    top = max(prediction.probabilities.values())
    threshold = spec.confidence_threshold
    abstained = threshold is not None and top < threshold
    rule = StoppingRule.from_manifest(bundle.manifest)
    recorded: Metrics = request.app.state.metrics
    recorded.observe_stages(timings.ms)
    return SessionAnswer(
        label=prediction.label,
        abstained=abstained,
        probabilities=prediction.probabilities,
        settled=rule.settled(partial.turn_deg, top),
        n_points_fused=prediction.n_points,
        timings_ms=timings.ms,
        **common,
    )
