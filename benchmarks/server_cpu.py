"""The server's CPU time per request, by route: what throughput on the 2 cores is made of.

    python benchmarks/server_cpu.py [--requests 30] [--rounds 2] [--bundle bundles/default]

A capture's answer costs the service more CPU than its pipeline stages (`timings_ms`): the
event loop receives the 22 MB body, the multipart parser spools its depth part, the route reads
it back. This starts `python -m service` twice in each round, with multipart file parts written
into their spool on the event loop (`GARMENT_UPLOAD_WRITES_IN_PLACE=true`, the default) and with
Starlette's own writes, each chunk in a worker thread (`false`), the two in turn, and posts to
each, one request at a time:
- the committed sample capture (36 VGA frames) as multipart `.npy`, as robots send it;
- the same frames by the Open Inference Protocol's binary tensor extension (no multipart).
For each, the server process's CPU time (user + system, from /proc) per request, the client's
wall time p50, the server's own total p50 (`timings_ms`, the multipart route) and its RSS after
the requests. Prints the figures and writes reports/server_cpu.json.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import tritonclient.http as triton

if __package__ in (None, ""):  # run as a script: the repository's root is not on the path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.scene_latency import post_binary, post_multipart  # noqa: E402
from benchmarks.served import served_process  # noqa: E402
from benchmarks.soak import rss_mb  # noqa: E402
from model_export.sensor.upload import read_wire  # noqa: E402
from service.bundle import load_bundle  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
SAMPLE = REPO / "samples" / "capture"
VARIANTS = {"in place (default)": "true", "Starlette's, a thread per chunk": "false"}


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of the process so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def measure(writes: str, bundle: Path, n: int) -> dict:
    """One server started with the given writes; n requests by each route."""
    capture = read_wire(SAMPLE)
    meta = json.loads((SAMPLE / "meta.json").read_text())
    depth = capture.depth
    buf = io.BytesIO()
    np.save(buf, depth)
    env = {"GARMENT_UPLOAD_WRITES_IN_PLACE": writes}
    out: dict = {}
    with served_process(bundle, env=env) as (url, _, proc), httpx.Client(timeout=120) as http:
        oip = triton.InferenceServerClient(url.removeprefix("http://"), network_timeout=120)
        model = load_bundle(bundle).bundle_id
        for _ in range(2):  # warm both routes
            post_multipart(http, url, meta, depth)
            post_binary(oip, model, capture, depth)
        for route in ("multipart", "binary"):
            walls, totals = [], []
            start = cpu_seconds(proc.pid)
            for _ in range(n):
                if route == "multipart":
                    wall, answer = post_multipart(http, url, meta, depth)
                    totals.append(answer["timings_ms"]["total"])
                else:
                    wall, _answer = post_binary(oip, model, capture, depth)
                walls.append(wall)
            cpu_ms = (cpu_seconds(proc.pid) - start) / n * 1000.0
            out[route] = {"server_cpu_ms_per_request": round(cpu_ms, 1),
                          "client_wall_p50_ms": round(statistics.median(walls), 1)}  # fmt: skip
            if totals:
                out[route]["server_total_p50_ms"] = round(statistics.median(totals), 1)
        out["rss_mib_after"] = round(rss_mb(proc.pid), 1)
        oip.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--requests", type=int, default=30)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--bundle", type=Path, default=REPO / "bundles" / "default")
    ap.add_argument("--out", type=Path, default=REPO / "reports" / "server_cpu.json")
    a = ap.parse_args()
    t0 = time.perf_counter()
    rounds: dict[str, list[dict]] = {name: [] for name in VARIANTS}
    for r in range(a.rounds):
        for name, writes in VARIANTS.items():
            got = measure(writes, a.bundle, a.requests)
            rounds[name].append(got)
            print(f"round {r + 1}, {name}: {json.dumps(got)}", flush=True)
    summary = {}
    for name, runs in rounds.items():
        summary[name] = {
            route: {
                key: round(statistics.median(run[route][key] for run in runs), 1)
                for key in runs[0][route]
            }  # fmt: skip
            for route in ("multipart", "binary")
        }
        rss = statistics.median(run["rss_mib_after"] for run in runs)
        summary[name]["rss_mib_after"] = round(rss, 1)
    report = {
        "what": "server CPU time per request (user + system), one request at a time, the sample "
        "capture (36 VGA frames; multipart .npy and OIP binary); medians over the rounds",
        "command": "python benchmarks/server_cpu.py " + " ".join(sys.argv[1:]),
        "cpu": platform.machine(),
        "cores": os.cpu_count(),
        "requests_per_route": a.requests,
        "rounds": a.rounds,
        "seconds": round(time.perf_counter() - t0, 1),
        "summary": summary,
        "runs": rounds,
    }
    a.out.write_text(json.dumps(report, indent=1) + "\n")
    for name, s in summary.items():
        print(f"{name}: multipart {s['multipart']}, binary {s['binary']}, "
              f"RSS {s['rss_mib_after']} MiB")  # fmt: skip
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
