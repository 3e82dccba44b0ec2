"""Multipart file parts written into their spool on the event loop, not in a thread per chunk.

Starlette spools each file part of a multipart body in a `SpooledTemporaryFile`: in memory up to
1 MB, then on disk. Past that size, `UploadFile.write` hands every chunk to a worker thread
(`run_in_threadpool`), so that a slow disk cannot stall the event loop. A robot's depth part is
22 MB (36 VGA frames as `.npy`): about 340 chunks, each a thread hop and a wake-up of the loop
when it is done. Written in place instead (a write into the page cache, tens of microseconds),
the server's CPU per request falls by about a third, the same bodies received
(`benchmarks/server_cpu.py`, reports/server_cpu.json). The parts still go to disk past 1 MB, so
a request waiting for a worker slot holds its body there, not in the process's memory.
"""

from __future__ import annotations

from starlette.datastructures import UploadFile

_STARLETTES_WRITE = UploadFile.write


async def _write_in_place(self: UploadFile, data: bytes) -> None:
    """`UploadFile.write` as Starlette does it for a spool still in memory, for every chunk."""
    if self.size is not None:
        self.size += len(data)
    self.file.write(data)


def write_uploads_in_place(on: bool = True) -> None:
    """From now on, every multipart file part of this process is written as it arrives, on the
    event loop's thread; `on=False` puts Starlette's own `write` back (`Settings`'
    `upload_writes_in_place`). The method is the class's, so the last app created decides."""
    UploadFile.write = _write_in_place if on else _STARLETTES_WRITE  # type: ignore[method-assign]
