"""A capture of a robot's size through a request's steps once, before the service is ready.

Off by default; `GARMENT_WARM_UP_FULL_SIZE=true` turns it on (`Settings.warm_up_full_size`).

`service.warmup` compiles and loads every stage on a small capture. But a service started on a
machine whose memory nobody had touched yet still paid on its first VGA request: each page of
the 22 MB body and of the frames' buffers was faulted in for the first time. In the scene
benchmark's setting (`benchmarks/scene_latency.py`: the client holds its captures and has run
its in-process comparisons, then starts the service), the 36-view capture's client time:

- without this pass: first request 418 and 420 ms (server 301 and 315 ms: decode 87 and 89
  against 7-11 later, segmentation 81-88 against 30-32), the second 267 and 219 ms;
- with it on the event loop's thread: 285 ms;
- with it on a request thread (as the lifespan runs it): 216, 246, 277 and 153 ms; with the
  heap's free pages handed back after it (`release_free_memory`, as now), 204 and 328 ms.

Why it is off: the service's resident memory when ready, without the pass 490 MiB; with it
and the trim about 490 in three starts of five and about 527 in the other two (smaps_rollup,
MALLOC_ARENA_MAX=2). 4 clients for 1 min (`benchmarks/soak.py --clients 4 --minutes 1`),
without and with it in turn: RSS peak 551.6 against 588.0 MiB (616 MB), past the 600 MB budget.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import tempfile
import time
from dataclasses import replace

import numpy as np
from starlette.formparsers import MultiPartParser

from service.api.decode import DepthPart, decode_depth
from service.bundle import Bundle
from service.pipeline.capture import Intrinsics
from service.pipeline.flow import Timings, classify_cloud, fuse_capture
from service.warmup import sphere_capture

# A robot's capture: 36 views of a VGA depth camera (a Kinect v1's intrinsics).
FULL_SIZE = Intrinsics(fx=525.0, fy=525.0, cx=319.5, cy=239.5, width=640, height=480)
FULL_SIZE_VIEWS = 36


def warm_full_size(bundle: Bundle) -> Timings:
    """36 VGA frames of uint16 millimetres as one .npy, spooled to disk as Starlette spools a
    part, read back, decoded, fused and classified; then the heap's free pages handed back
    (`release_free_memory`), once the pass's buffers are all free. Call it on a request thread.
    Returns the pass's stage times."""
    timings = _full_size_pass(bundle)
    release_free_memory()
    return timings


def _full_size_pass(bundle: Bundle) -> Timings:
    # Four views rendered, each sent nine times (a robot may repeat a frame): the sizes of 36
    # views without rendering 36 (0.5 s).
    four = sphere_capture(4, intrinsics=FULL_SIZE)
    repeat = FULL_SIZE_VIEWS // 4
    capture = replace(four, depth=np.tile(four.depth, (repeat, 1, 1)),
                      T_world_camera=np.tile(four.T_world_camera, (repeat, 1, 1)),
                      T_world_gripper=np.tile(four.T_world_gripper, (repeat, 1, 1)))  # fmt: skip
    timings = Timings()
    t = time.perf_counter()
    # Spooled as Starlette spools a part: to disk past its in-memory size.
    with tempfile.SpooledTemporaryFile(max_size=MultiPartParser.spool_max_size) as spool:
        np.save(spool, np.round(capture.depth_m * 1000.0).astype(np.uint16))
        spool.seek(0)
        part = DepthPart(filename="depth.npy", data=spool.read())
    millimetres = decode_depth([part], "mm")
    timings.stage("decode", t)
    points = fuse_capture(replace(capture, depth=millimetres), bundle.preprocessing,
                          timings=timings)  # fmt: skip
    classify_cloud(points, bundle.encoder, bundle.classifier, bundle.preprocessing, timings)
    return timings


def release_free_memory() -> bool:
    """Hand the heap's free pages back to the system (glibc's `malloc_trim`); False where the C
    library has none. The pass's buffers are free by now, but glibc kept them: the service's
    resident memory when ready was 543-555 MiB after the pass, 490-527 after the pass and
    the trim, 490 without either (smaps_rollup, MALLOC_ARENA_MAX=2)."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        trim = libc.malloc_trim
    except (OSError, AttributeError):
        return False
    trim.argtypes = [ctypes.c_size_t]
    trim(0)
    return True
