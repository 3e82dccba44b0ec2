"""Service settings, read from the environment (prefix GARMENT_) when create_app() runs."""

from __future__ import annotations

from pathlib import Path

from pydantic_settings import BaseSettings, SettingsConfigDict

DEFAULT_BUNDLE = Path(__file__).resolve().parent.parent / "bundles" / "default"


class Settings(BaseSettings):
    """Host, port, bundle and limits of one service process."""

    model_config = SettingsConfigDict(env_prefix="GARMENT_", frozen=True)

    host: str = "127.0.0.1"
    port: int = 8000
    bundle_dir: Path = DEFAULT_BUNDLE
    max_body_bytes: int = 256 * 1024 * 1024
    # The whole body must arrive within this; a trickling upload is cut off with 408.
    body_timeout_s: float = 60.0
    # One request runs the pipeline at a time: it already keeps both cores busy (segmentation
    # and ONNX Runtime on two threads each), so a second beside it added no throughput (4
    # clients: 6.17 answered captures/s with one slot, 6.18 with two, one run after the
    # other) and held a second request's buffers (RSS peak 602 against 688 MiB; the README's
    # throughput row).
    max_concurrent_requests: int = 1
    # Requests beyond the running ones wait here (at most this many, each at most this long)
    # before 503 overloaded: a burst of a few robots is absorbed, a flood is refused at once.
    max_queued_requests: int = 12
    queue_wait_s: float = 2.0
    # Sessions (POST /v1/sessions): at most this many open at once, each closed after this
    # many idle seconds, each holding at most this many bytes of segmented frames.
    max_sessions: int = 4
    session_idle_s: float = 60.0
    session_max_bytes: int = 128 * 1024 * 1024
    # Pose refinement (pipeline.refine) when a request does not say (reports/capture_faults.md).
    refine_poses: bool = False
    onnx_threads: int = 2
    # Multipart file parts past 1 MB written into their spool file on the event loop
    # (service.api.uploads: a third less server CPU a capture); False gives Starlette's own
    # writes, each chunk in a worker thread, for a temp folder on a disk slow enough to stall.
    upload_writes_in_place: bool = True
    # One capture of a robot's size through every stage on a request thread before ready
    # (service.api.warm): a warm first VGA request on a machine whose memory is fresh (the
    # 36-view scene's first request 216-268 -> 157-199 ms, as fast as the second), and a heap
    # that later requests reuse instead of faulting in (their server p50 128.2 -> 96.8 ms).
    warm_up_full_size: bool = True
    # After the warm-up, the libraries' pages that only start-up used (LLVM's, most of
    # open3d's) dropped from the process (service.api.warm.release_start_up_pages): with the
    # full-size pass, the 4-client peak 653-670 -> 523-534 MiB.
    release_start_up_pages: bool = True
    log_level: str = "info"
