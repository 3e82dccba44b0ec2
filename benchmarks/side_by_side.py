"""Two services started side by side and posted to in turn: a change measured on a machine whose
speed moves.

    python benchmarks/side_by_side.py [--a-root PATH] [--a-env K=V ...] [--b-env K=V ...]
                                      [--views 36,90] [--rounds 12]

This project's machines swing 2-3x in speed within minutes, so two benchmark runs one after the
other compare the machine as much as the code. Here both services run at once: service A from
`--a-root` (another checkout of the repository, e.g. `git worktree add /tmp/old <commit>`; by
default this one) with `--a-env`, service B from this checkout with `--b-env`. Each is started
as `python -m service` with its checkout's own code and bundle, and waits idle while the other
answers. The scene captures of `benchmarks/scene_latency.py` (synthetic, our own sensor) are
posted as multipart `.npy` stacks to A and B in turn, the order swapped every round, after one
warm-up request each. Printed per service and capture: the medians of the client's wall time,
of the server's CPU time and minor page faults per request (from /proc), and of every stage of
the answer's `timings_ms`, then each service's resident memory. Nothing is written.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import httpx
import numpy as np

if __package__ in (None, ""):  # run as a script: the repository's root is not on the path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.scene_latency import _meta, _mm, post_multipart, scene_capture  # noqa: E402
from benchmarks.served import free_port  # noqa: E402
from benchmarks.soak import rss_mb  # noqa: E402
from service.client import GarmentClient  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TICKS_MS = 1000.0 / os.sysconf("SC_CLK_TCK")


def process_counters(pid: int) -> tuple[int, float]:
    """(minor page faults, user + system CPU ms) of a process so far, from /proc/<pid>/stat."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return int(fields[7]), (int(fields[11]) + int(fields[12])) * TICKS_MS


def environment(pairs: list[str]) -> dict[str, str]:
    """`K=V` arguments as a dict; a pair without `=` is refused."""
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise SystemExit(f"not K=V: {pair!r}")
        out[key] = value
    return out


def start(root: Path, extra: dict[str, str]) -> tuple[subprocess.Popen, str]:
    """`python -m service` from the checkout `root` (its code and its default bundle)."""
    port = free_port()
    env = dict(os.environ, GARMENT_PORT=str(port), GARMENT_HOST="127.0.0.1",
               GARMENT_LOG_LEVEL="warning", MALLOC_ARENA_MAX="2", PYTHONPATH=str(root),
               GARMENT_BUNDLE_DIR=str(root / "bundles" / "default"), **extra)  # fmt: skip
    proc = subprocess.Popen([sys.executable, "-m", "service"], cwd=root, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    return proc, f"http://127.0.0.1:{port}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--a-root", type=Path, default=REPO)
    ap.add_argument("--a-env", nargs="*", default=[])
    ap.add_argument("--b-env", nargs="*", default=[])
    ap.add_argument("--views", default="36,90")
    ap.add_argument("--rounds", type=int, default=12)
    a = ap.parse_args()
    roots = {"A": a.a_root.resolve(), "B": REPO}
    envs = {"A": environment(a.a_env), "B": environment(a.b_env)}
    services = {name: start(roots[name], envs[name]) for name in roots}
    try:
        for name, (_, url) in services.items():
            with GarmentClient(url) as client:
                if not client.wait_until_ready(300):
                    raise SystemExit(f"service {name} did not become ready in 300 s")
        results: dict[tuple[int, str], dict[str, list[float]]] = {}
        with httpx.Client(timeout=120) as http:
            for n in (int(v) for v in a.views.split(",")):
                capture = scene_capture(n)
                meta, depth = _meta(capture), _mm(capture)
                for _, url in services.values():
                    post_multipart(http, url, meta, depth)
                for r in range(a.rounds):
                    for name in ["A", "B"] if r % 2 == 0 else ["B", "A"]:
                        proc, url = services[name]
                        faults0, cpu0 = process_counters(proc.pid)
                        wall, body = post_multipart(http, url, meta, depth)
                        faults1, cpu1 = process_counters(proc.pid)
                        row = results.setdefault((n, name), {})
                        row.setdefault("client_wall", []).append(wall)
                        row.setdefault("server_cpu", []).append(cpu1 - cpu0)
                        row.setdefault("minor_faults", []).append(faults1 - faults0)
                        for stage, ms in body["timings_ms"].items():
                            row.setdefault(stage, []).append(ms)
        for (n, name), row in results.items():
            medians = {k: round(float(np.median(v)), 1) for k, v in row.items()}
            print(f"{n} views, {name} ({roots[name]}, {envs[name] or 'defaults'}): {medians}")
        for name, (proc, _) in services.items():
            print(f"{name}: RSS {rss_mb(proc.pid):.0f} MiB")
    finally:
        for proc, _ in services.values():
            proc.terminate()
            proc.wait(timeout=60)


if __name__ == "__main__":
    main()
