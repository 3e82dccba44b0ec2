"""The service started as a robot's pod starts it (`python -m service`), for the HTTP benchmarks."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from service.client import GarmentClient

REPO = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def served(
    bundle_dir: Path | None = None, ready_timeout_s: float = 120.0
) -> Iterator[tuple[str, float]]:
    """The service's URL and the seconds it took to report ready; stopped on leaving."""
    with served_process(bundle_dir, ready_timeout_s) as (url, seconds, _):
        yield url, seconds


@contextmanager
def served_process(
    bundle_dir: Path | None = None,
    ready_timeout_s: float = 120.0,
    env: dict[str, str] | None = None,
) -> Iterator[tuple[str, float, subprocess.Popen]]:
    """`served`, with more environment for the service (`env`, e.g. GARMENT_ settings) and its
    process (for its CPU time and memory)."""
    port = free_port()
    full = dict(os.environ, GARMENT_PORT=str(port), GARMENT_HOST="127.0.0.1",
                GARMENT_LOG_LEVEL="warning", **(env or {}))  # fmt: skip
    if bundle_dir is not None:
        full["GARMENT_BUNDLE_DIR"] = str(bundle_dir)
    url = f"http://127.0.0.1:{port}"
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "service"], cwd=REPO, env=full,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        with GarmentClient(url) as client:
            if not client.wait_until_ready(ready_timeout_s, poll_s=0.05):
                raise SystemExit(f"the service did not become ready in {ready_timeout_s:g} s")
        yield url, time.perf_counter() - t0, proc
    finally:
        proc.terminate()
        proc.wait(timeout=60)


def write_report(stem: str, report: dict[str, Any], markdown: str) -> None:
    """reports/<stem>.json and reports/<stem>.md."""
    (REPO / "reports").mkdir(exist_ok=True)
    (REPO / "reports" / f"{stem}.json").write_text(json.dumps(report, indent=1) + "\n")
    (REPO / "reports" / f"{stem}.md").write_text(markdown)
