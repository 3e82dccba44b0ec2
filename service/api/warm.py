"""A capture of a robot's size through a request's steps before the service is ready, and the
start-up's memory handed back.

On by default; `GARMENT_WARM_UP_FULL_SIZE=false` turns the pass off, and
`GARMENT_RELEASE_START_UP_PAGES=false` keeps the libraries' start-up pages (`Settings`).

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

The pass costs memory (up to 37 MiB more resident when ready, the sixteenth session's
measurement), and was off until the libraries' start-up pages were dropped after it
(`release_start_up_pages`), which more than pays for it. The two together against neither,
started in turn (2026-12-21, this machine's kernel 6.18; MALLOC_ARENA_MAX=2):

- `benchmarks/soak.py --clients 4 --minutes 1`, twice each: RSS when ready 589 / 588 ->
  472 / 441 MiB, peak 670 / 653 -> **523 / 534 MiB**; 6.32 / 10.73 -> 7.70 / 11.07 answered a
  second (the machine's speed moved between the rounds);
- the 36-view scene capture posted first and second after start, three starts each: first
  request 268 / 216 / 229 ms -> 164 / 157 / 199 (server 178 / 155 / 167 -> 123 / 111 / 134),
  each as fast as the second request after it (156 / 124 / 204).

The pass also makes every later request faster, not only the first: after it, a request's
buffers are reused from the heap instead of being mapped and faulted in afresh each time (most
likely glibc's mmap threshold, which rises each time a large mapped buffer is freed; the faults
are measured, the cause is not). Two services side by side, the scene captures posted to each in
turn 20 times (`benchmarks/side_by_side.py`): without the pass and the release, and with both,
server p50 at 36 views 128.2 -> 96.8 ms and at 90 views 221.5 -> 181.3; minor page faults a
request 4,490 -> 247 and 4,285 -> 629; server CPU 200 -> 155 ms a 36-view request; RSS after the
run 525 -> 371 MiB. The pass alone takes the faults away (245 a request with the release off;
2,350 with the pass off and the release on).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import re
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from starlette.formparsers import MultiPartParser

from service.api.decode import DepthPart, decode_depth, spooled_contents
from service.bundle import Bundle
from service.pipeline.capture import Intrinsics
from service.pipeline.flow import Timings, classify_cloud, fuse_capture
from service.warmup import sphere_capture

log = logging.getLogger(__name__)

# A robot's capture: 36 views of a VGA depth camera (a Kinect v1's intrinsics).
FULL_SIZE = Intrinsics(fx=525.0, fy=525.0, cx=319.5, cy=239.5, width=640, height=480)
FULL_SIZE_VIEWS = 36


def warm_full_size(bundle: Bundle, release_pages: bool = True) -> Timings:
    """36 VGA frames of uint16 millimetres as one .npy, spooled to disk as Starlette spools a
    part, read back, decoded, fused and classified; then the heap's free pages handed back
    (`release_free_memory`), once the pass's buffers are all free. Call it on a request thread.

    release_pages : then also drop the libraries' start-up pages from the process
        (`release_start_up_pages`) and run the pass once more, so that the pages a request
        uses are mapped again before ready and those only start-up used are not.

    Returns the (last) pass's stage times."""
    timings = _full_size_pass(bundle)
    release_free_memory()
    if release_pages:
        release_start_up_pages()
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
        part = DepthPart("depth.npy", spooled_contents(spool))  # mapped, as a request's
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


MADV_DONTNEED = 4  # Linux's value (asm-generic/mman-common.h), on every architecture it runs


@dataclass(frozen=True)
class Mapping:
    """One mapping of /proc/self/smaps: its address range, permissions, path and page counts."""

    start: int
    end: int
    permissions: str
    inode: int
    path: str
    kib: dict[str, int]

    @property
    def clean_file_pages(self) -> bool:
        """Read-only pages of a regular file that the process never wrote to: each is the file's
        own page in the page cache, so unmapped it reads back the same from the file."""
        return (self.inode != 0 and self.path.startswith("/") and not self.path.startswith("/dev/")
                and not self.path.endswith("(deleted)") and "w" not in self.permissions
                and self.kib.get("Anonymous", 1) == 0 and self.kib.get("Private_Dirty", 1) == 0
                and self.kib.get("Swap", 1) == 0  # a written page may be in swap, not resident
                and self.kib.get("Rss", 0) > 0)  # fmt: skip


_HEADER = re.compile(r"^([0-9a-f]+)-([0-9a-f]+) (\S+) \S+ \S+ (\d+)\s*(.*)$")


def smaps_mappings(text: str) -> list[Mapping]:
    """The mappings of a /proc/<pid>/smaps text, with their kB fields (Rss, Anonymous, ...)."""
    mappings: list[Mapping] = []
    for line in text.splitlines():
        header = _HEADER.match(line)
        if header:
            start, end, permissions, inode, path = header.groups()
            mappings.append(Mapping(int(start, 16), int(end, 16), permissions, int(inode),
                                    path.strip(), {}))  # fmt: skip
        elif mappings and line.endswith(" kB"):
            name, _, value = line.partition(":")
            mappings[-1].kib[name] = int(value.split()[0])
    return mappings


def release_start_up_pages(smaps: str = "/proc/self/smaps") -> int:
    """Drop from the process the pages of its libraries' code and read-only data that are still
    the files' own (`Mapping.clean_file_pages`), with madvise(MADV_DONTNEED); returns the MiB
    dropped (0 where there is no /proc or no madvise).

    Importing numba maps nearly all of LLVM's library (96 of its 109 MiB, read ahead in large
    pieces by the kernel), and open3d's nearly all of its own (108 MiB); the service then runs
    a small part of either. A dropped page stays in the page cache, and one the process touches
    again is mapped back on a minor fault, the same bytes; a page the process wrote to (data,
    relocations) is never dropped. In process, after the full-size pass: resident 594 MiB,
    395 after this, 443 after one more pass had mapped back what a request uses."""
    try:
        text = Path(smaps).read_text()
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        madvise = libc.madvise
    except (OSError, AttributeError):
        return 0
    madvise.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int]
    madvise.restype = ctypes.c_int
    dropped = 0
    for m in smaps_mappings(text):
        released = m.clean_file_pages and os.path.isfile(m.path)
        if released and madvise(m.start, m.end - m.start, MADV_DONTNEED) == 0:
            dropped += m.kib["Rss"]
    log.info("%d MiB of the libraries' start-up pages dropped from the process", dropped // 1024)
    return dropped // 1024
