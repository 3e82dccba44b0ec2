"""Load and soak: many clients, good captures and bad inputs mixed, against a real uvicorn.

    python benchmarks/soak.py [--clients 10] [--minutes 5] [--bundle bundles/default]

Starts `python -m service` on a free loopback port and waits until it is ready. Each good
capture is first sent alone, for its reference label. Then `--clients` threads post for
`--minutes`, each request a good capture (70 %) or one of a catalogue of bad inputs, each with
its own X-Request-ID. Every answer is checked:
- a good capture gets 200 with the reference label, or 503 `overloaded` with Retry-After;
- a bad input gets its documented 4xx code, or that same 503;
- the request id comes back in the header (and in the body of a 200) and is never repeated.
Anything else counts as a failure. The server's RSS is read from /proc every second. After the
warm-up (the first minute, or a fifth of the run if shorter) its drift, the mean of the last
minute minus that of the first, must stay within +-50 MB; its range (two pipelines' transient
buffers) is reported beside it.
Prints the figures and writes reports/soak.json; reports/reliability.md quotes them. Loopback
only; the run is bounded by `--minutes`.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import random
import socket
import statistics
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import httpx
import numpy as np

from service.client import GarmentClient

REPO = Path(__file__).resolve().parent.parent
SAMPLE = REPO / "samples" / "capture"
GOOD_SHARE = 0.7
RSS_BAND_MB = 50.0


@dataclass(frozen=True)
class Request:
    """One request of the catalogue and the answers it may get (besides 503 overloaded)."""

    name: str
    good: bool
    content: bytes
    content_type: str
    expect: frozenset[int]
    code: str | None = None  # the stable error code a bad input must get


def _multipart(parts: list[tuple[str, str | None, str, bytes]]) -> tuple[bytes, str]:
    """(name, filename, content type, bytes) parts as a multipart body and its content type."""
    boundary = uuid.uuid4().hex
    out = io.BytesIO()
    for name, filename, ctype, data in parts:
        disposition = f'form-data; name="{name}"' + (f'; filename="{filename}"' if filename else "")
        out.write(f"--{boundary}\r\nContent-Disposition: {disposition}\r\n".encode())
        out.write(f"Content-Type: {ctype}\r\n\r\n".encode() + data + b"\r\n")
    out.write(f"--{boundary}--\r\n".encode())
    return out.getvalue(), f"multipart/form-data; boundary={boundary}"


def _capture(meta: dict, depth: np.ndarray, name: str) -> Request:
    buf = io.BytesIO()
    np.save(buf, depth)
    parts = [("meta", None, "application/json", json.dumps(meta).encode()),
             ("depth", "depth.npy", "application/octet-stream", buf.getvalue())]  # fmt: skip
    body, ctype = _multipart(parts)
    return Request(name, True, body, ctype, frozenset({200}))


def catalogue() -> list[Request]:
    """Good captures (the sample, every other view of it, its ROS form) and bad inputs."""
    meta = json.loads((SAMPLE / "meta.json").read_text())
    with np.load(SAMPLE / "depth.npz") as npz:
        depth = npz[npz.files[0]]
    half = dict(meta, T_world_gripper=meta["T_world_gripper"][::2])
    ros = dict(meta, depth_unit="16UC1")
    good = [_capture(meta, depth, "sample"), _capture(half, depth[::2], "every other view"),
            _capture(ros, depth, "sample, ROS depth encoding")]  # fmt: skip
    npy = io.BytesIO()
    np.save(npy, depth)
    header_lie = npy.getvalue()[:128].replace(b"(36, 480, 640)", b"(1000000, 480, 640)")
    nan_pose = dict(meta, T_world_gripper=[[[float("nan")] * 4] * 4] * len(depth))
    m = json.dumps(meta).encode()

    def bad(name: str, parts: list, status: int, code: str) -> Request:
        body, ctype = _multipart(parts)
        return Request(name, False, body, ctype, frozenset({status}), code)

    octet = "application/octet-stream"
    return good + [
        bad("npy header claims a million frames", [("meta", None, "application/json", m),
            ("depth", "d.npy", octet, header_lie + b"\0" * 1000)], 422, "invalid_capture"),
        bad("meta of nested brackets", [("meta", None, "application/json", b"[" * 100_000),
            ("depth", "d.npy", octet, npy.getvalue()[:4096])], 422, "invalid_meta"),
        bad("NaN gripper poses", [("meta", None, "application/json",
            json.dumps(nan_pose).encode()),
            ("depth", "d.npy", octet, npy.getvalue())], 422, "invalid_capture"),
        bad("no depth part", [("meta", None, "application/json", m)], 422, "invalid_request"),
        Request("JSON body", False, m, "application/json", frozenset({415}),
                "unsupported_media_type"),
        bad("depth is not an array", [("meta", None, "application/json", m),
            ("depth", "d.npy", octet, b"\x93NUMPY garbage")], 422, "invalid_capture"),
    ]  # fmt: skip


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS")


def rss_summary(rss: list[tuple[float, float]], ready: float, warm_s: float) -> dict:
    """RSS figures after the warm-up: range, and drift (the mean of the last minute, or fifth,
    minus that of the first after the warm-up): a leak drifts, transient buffers only swing."""
    after = [(s, m) for s, m in rss if s >= warm_s]
    span = after[-1][0] - after[0][0]
    window = min(60.0, span / 3)
    first = [m for s, m in after if s <= after[0][0] + window]
    last = [m for s, m in after if s >= after[-1][0] - window]
    drift = float(np.mean(last) - np.mean(first))
    values = [m for _, m in after]
    return {"ready": round(ready, 1), "warm_up_s": warm_s,
            "after_warm_up_min": round(min(values), 1), "after_warm_up_max": round(max(values), 1),
            "peak": round(max(m for _, m in rss), 1),
            "drift_window_s": round(window, 1), "drift": round(drift, 1),
            "flat_within_band": bool(abs(drift) <= RSS_BAND_MB)}  # fmt: skip


def post(client: httpx.Client, url: str, req: Request) -> tuple[httpx.Response, str]:
    rid = uuid.uuid4().hex
    r = client.post(f"{url}/v1/classify", content=req.content, timeout=60,
                    headers={"content-type": req.content_type, "x-request-id": rid})  # fmt: skip
    return r, rid


def judge(req: Request, r: httpx.Response, rid: str, reference: dict[str, str]) -> str | None:
    """Why an answer is a failure, or None when it is one the request may get."""
    if r.headers.get("x-request-id") != rid:
        return "request id not echoed"
    try:
        body = r.json()
    except ValueError:
        return f"status {r.status_code} with a body that is not JSON"
    if r.status_code == 503:
        ok = body.get("code") == "overloaded" and r.headers.get("retry-after")
        return None if ok else f"503 {body.get('code')} without a retry"
    if r.status_code not in req.expect:
        return f"status {r.status_code} ({body.get('code')})"
    if req.good:
        if body.get("request_id") != rid:
            return "request id not in the body"
        if body["label"] != reference[req.name]:
            return f"label {body['label']} != {reference[req.name]} when sent alone"
    elif body.get("code") != req.code:
        return f"code {body.get('code')} != {req.code}"
    return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--clients", type=int, default=10)
    ap.add_argument("--minutes", type=float, default=5.0)
    ap.add_argument("--bundle", type=Path, default=REPO / "bundles" / "default")
    ap.add_argument("--out", type=Path, default=REPO / "reports" / "soak.json")
    a = ap.parse_args()
    requests = catalogue()
    port = _free_port()
    url = f"http://127.0.0.1:{port}"
    # As the Dockerfile, deploy/ and scripts/serve.sh run it: two malloc arenas.
    env = dict(os.environ, GARMENT_PORT=str(port), GARMENT_HOST="127.0.0.1",
               GARMENT_BUNDLE_DIR=str(a.bundle), GARMENT_LOG_LEVEL="warning",
               MALLOC_ARENA_MAX=os.environ.get("MALLOC_ARENA_MAX", "2"))  # fmt: skip
    proc = subprocess.Popen([sys.executable, "-m", "service"], cwd=REPO, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        with GarmentClient(url) as garments:
            ready = garments.wait_until_ready(120)
        if not ready:
            raise SystemExit("the service did not become ready in 120 s")
        rss_ready = rss_mb(proc.pid)
        reference: dict[str, str] = {}
        with httpx.Client() as client:
            for req in requests:
                r, rid = post(client, url, req)
                why = judge(req, r, rid, reference) if not req.good else None
                if req.good:
                    r.raise_for_status()
                    reference[req.name] = r.json()["label"]
                elif why:
                    raise SystemExit(f"{req.name} sent alone: {why}")
        print(f"ready, RSS {rss_ready:.0f} MB; reference labels {reference}", flush=True)

        lock = threading.Lock()
        records: list[dict] = []
        failures: list[str] = []
        ids: set[str] = set()
        stop = time.monotonic() + a.minutes * 60
        started = time.monotonic()
        rss: list[tuple[float, float]] = []
        goods = [r for r in requests if r.good]
        bads = [r for r in requests if not r.good]

        def client_loop(seed: int) -> None:
            rng = random.Random(seed)
            with httpx.Client() as client:
                while time.monotonic() < stop:
                    req = rng.choice(goods) if rng.random() < GOOD_SHARE else rng.choice(bads)
                    t = time.perf_counter()
                    try:
                        r, rid = post(client, url, req)
                        why = judge(req, r, rid, reference)
                        status = r.status_code
                    except httpx.HTTPError as e:
                        rid, why, status = "", f"{type(e).__name__}: {e}", 0
                    with lock:
                        if rid in ids:
                            why = why or "request id repeated"
                        ids.add(rid)
                        records.append({"good": req.good, "status": status,
                                        "ms": (time.perf_counter() - t) * 1000})  # fmt: skip
                        if why:
                            failures.append(f"{req.name}: {why}")
                    if status == 503:
                        time.sleep(float(r.headers.get("retry-after", "1")) * rng.random())

        def sampler() -> None:
            while time.monotonic() < stop:
                rss.append((time.monotonic() - started, rss_mb(proc.pid)))
                time.sleep(1.0)

        threads = [threading.Thread(target=client_loop, args=(i,)) for i in range(a.clients)]
        threads.append(threading.Thread(target=sampler))
        for t in threads:
            t.start()
        while any(t.is_alive() for t in threads):
            time.sleep(5)
            with lock:
                n, f = len(records), len(failures)
            print(f"  {time.monotonic() - started:5.0f} s: {n} answers, {f} failures, "
                  f"RSS {rss[-1][1] if rss else 0:.0f} MB", flush=True)  # fmt: skip
        for t in threads:
            t.join()
    finally:
        proc.terminate()
        code = proc.wait(timeout=60)
    seconds = a.minutes * 60
    warm = min(60.0, seconds / 5)
    good_ok = [rec for rec in records if rec["good"] and rec["status"] == 200]
    lat = sorted(rec["ms"] for rec in good_ok)
    by_status: dict[str, int] = {}
    for rec in records:
        by_status[str(rec["status"])] = by_status.get(str(rec["status"]), 0) + 1
    report = {
        "command": "python benchmarks/soak.py " + " ".join(sys.argv[1:]),
        "clients": a.clients, "minutes": a.minutes, "cores": os.cpu_count(),
        "bundle": str(a.bundle.relative_to(REPO) if a.bundle.is_relative_to(REPO) else a.bundle),
        "catalogue": [{"name": r.name, "good": r.good, "expect": sorted(r.expect), "code": r.code}
                      for r in requests],
        "requests": len(records), "by_status": by_status,
        "good_answered": len(good_ok),
        "good_answered_per_s": round(len(good_ok) / seconds, 2),
        "refused_overloaded_share": round(by_status.get("503", 0) / max(1, len(records)), 4),
        "good_latency_ms": {"p50": round(statistics.median(lat), 1),
                            "p90": round(lat[int(0.9 * (len(lat) - 1))], 1),
                            "p99": round(lat[int(0.99 * (len(lat) - 1))], 1)} if lat else None,
        "failures": len(failures), "failure_examples": sorted(set(failures))[:20],
        "malloc_arena_max": env["MALLOC_ARENA_MAX"],
        "rss_mb": rss_summary(rss, rss_ready, warm),
        "exit_code": code,
    }  # fmt: skip
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(report, indent=1) + "\n")
    print(json.dumps({k: v for k, v in report.items() if k != "catalogue"}, indent=1))


if __name__ == "__main__":
    main()
