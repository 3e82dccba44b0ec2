"""A Python client for the service, and the `garment-classify` command.

    garment-classify samples/capture --url http://127.0.0.1:8000
    garment-classify cap1.npz cap2/ --json --confidence-threshold 0.6

A capture is either a folder holding `meta.json` and the depth frames (`depth.npz` or
`depth.npy` with an [N, H, W] stack, or one 16-bit PNG per frame, sorted by name), or an `.npz`
file with a `depth` stack and a `meta` entry holding the meta JSON as a string. Only httpx and
numpy are needed; nothing of the pipeline is imported.
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

BAR_WIDTH = 30


class ServiceAnswerError(RuntimeError):
    """The service refused the request: its status, stable code and sentence."""

    def __init__(self, status: int, code: str, message: str) -> None:
        super().__init__(f"{status} {code}: {message}")
        self.status, self.code, self.message = status, code, message


def load_capture(path: Path) -> tuple[str, list[tuple[str, bytes, str]]]:
    """The meta JSON text and the depth parts (filename, bytes, media type) of a capture."""
    if path.is_dir():
        meta = (path / "meta.json").read_text()
        for name in ("depth.npz", "depth.npy"):
            if (path / name).is_file():
                return meta, [(name, (path / name).read_bytes(), "application/octet-stream")]
        pngs = sorted(path.glob("*.png"))
        if not pngs:
            raise FileNotFoundError(f"{path} holds no depth.npz, depth.npy or PNG frames")
        return meta, [(p.name, p.read_bytes(), "image/png") for p in pngs]
    with np.load(path, allow_pickle=False) as npz:
        if "depth" not in npz or "meta" not in npz:
            raise KeyError(f"{path} must hold 'depth' and 'meta' (the meta JSON as a string)")
        meta, depth = str(npz["meta"]), npz["depth"]
    buf = io.BytesIO()
    np.save(buf, depth)
    return meta, [("depth.npy", buf.getvalue(), "application/octet-stream")]


class GarmentClient:
    """POSTs captures to one service. `http` may be any httpx.Client (a test passes FastAPI's
    TestClient); otherwise one is made for `url`."""

    def __init__(self, url: str = "http://127.0.0.1:8000", timeout_s: float = 60.0,
                 http: httpx.Client | None = None) -> None:  # fmt: skip
        self.url = url.rstrip("/")
        self.http = http or httpx.Client(timeout=timeout_s)

    def classify(
        self,
        meta: str | dict[str, Any],
        depth_parts: list[tuple[str, bytes, str]],
        confidence_threshold: float | None = None,
        request_id: str | None = None,
    ) -> dict[str, Any]:
        """The service's answer (label, probabilities, abstained, ...) for one capture."""
        meta_obj = json.loads(meta) if isinstance(meta, str) else dict(meta)
        if confidence_threshold is not None:
            meta_obj["confidence_threshold"] = confidence_threshold
        headers = {"X-Request-ID": request_id} if request_id else {}
        files = [("depth", part) for part in depth_parts]
        r = self.http.post(f"{self.url}/v1/classify", data={"meta": json.dumps(meta_obj)},
                           files=files, headers=headers)  # fmt: skip
        if r.status_code != 200:
            try:
                body = r.json()
                code, message = str(body["code"]), str(body["message"])
            except (ValueError, KeyError, TypeError):
                code, message = "unknown", r.text[:200]
            raise ServiceAnswerError(r.status_code, code, message)
        answer: dict[str, Any] = r.json()
        return answer

    def close(self) -> None:
        self.http.close()

    def __enter__(self) -> GarmentClient:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    def wait_until_ready(self, timeout_s: float = 60.0, poll_s: float = 0.3) -> bool:
        """Poll /v2/health/ready until it answers 200 (True) or `timeout_s` passes (False):
        a controller's start-up wait, a refused connection counting as not yet ready."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                if self.http.get(f"{self.url}/v2/health/ready", timeout=1).status_code == 200:
                    return True
            except httpx.TransportError:
                pass
            time.sleep(poll_s)
        return False

    def classify_path(self, path: Path, confidence_threshold: float | None = None) -> dict:
        """Load a capture from disk (`load_capture`) and classify it."""
        meta, parts = load_capture(path)
        return self.classify(meta, parts, confidence_threshold)


def bar_chart(probabilities: dict[str, float]) -> str:
    """One line per class, most probable first: name, a bar and the probability."""
    width = max(len(c) for c in probabilities)
    lines = []
    for c, p in sorted(probabilities.items(), key=lambda kv: -kv[1]):
        eighths = int(round(p * BAR_WIDTH * 8))
        bar = "█" * (eighths // 8) + ("▏▎▍▌▋▊▉"[eighths % 8 - 1] if eighths % 8 else "")
        lines.append(f"  {c:<{width}} {bar:<{BAR_WIDTH}} {p:.3f}")
    return "\n".join(lines)


def _progress(done: int, total: int) -> None:
    filled = int(BAR_WIDTH * done / total)
    sys.stderr.write(f"\r[{'#' * filled}{'.' * (BAR_WIDTH - filled)}] {done}/{total}")
    sys.stderr.flush()
    if done == total:
        sys.stderr.write("\n")


def main(argv: list[str] | None = None, http: httpx.Client | None = None) -> int:
    ap = argparse.ArgumentParser(prog="garment-classify", description=__doc__,
                                 formatter_class=argparse.RawTextHelpFormatter)  # fmt: skip
    ap.add_argument("captures", type=Path, nargs="+")
    ap.add_argument("--url", default="http://127.0.0.1:8000")
    ap.add_argument("--json", action="store_true", help="one JSON answer per line")
    ap.add_argument("--confidence-threshold", type=float, default=None)
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds per request")
    a = ap.parse_args(argv)
    client = GarmentClient(a.url, a.timeout, http)
    failures = 0
    many = len(a.captures) > 1 and not a.json
    for i, path in enumerate(a.captures, 1):
        try:
            answer = client.classify_path(path, a.confidence_threshold)
        except ServiceAnswerError as exc:
            failures += 1
            if a.json:
                print(json.dumps({"capture": str(path), "status": exc.status, "code": exc.code,
                                  "message": exc.message}))  # fmt: skip
            else:
                print(f"{path}: refused, {exc}", file=sys.stderr)
        except (OSError, KeyError, ValueError, httpx.HTTPError) as exc:
            failures += 1
            print(f"{path}: {exc}", file=sys.stderr)
        else:
            if a.json:
                print(json.dumps({"capture": str(path), **answer}))
            else:
                unsure = " (abstained: below the threshold)" if answer["abstained"] else ""
                print(f"{path}: {answer['label']}{unsure}\n{bar_chart(answer['probabilities'])}")
        if many:
            _progress(i, len(a.captures))
    return 2 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
