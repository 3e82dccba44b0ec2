"""A Python client for the service, and the `garment-classify` command.

    garment-classify samples/capture --url http://127.0.0.1:8000
    garment-classify cap1.npz cap2/ --json --confidence-threshold 0.6
    garment-classify samples/capture --stream 4     # a session, 4 frames a request, until settled

A capture is either a folder holding `meta.json` and the depth frames (`depth.npz` or
`depth.npy` with an [N, H, W] stack, or one 16-bit PNG per frame, sorted by name), or an `.npz`
file with a `depth` stack and a `meta` entry holding the meta JSON as a string. Only httpx and
numpy are needed; nothing of the pipeline is imported.
"""

from __future__ import annotations

import argparse
import contextlib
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


def _raise_for_answer(r: httpx.Response, ok: tuple[int, ...] = (200,)) -> dict[str, Any]:
    if r.status_code not in ok:
        try:
            body = r.json()
            code, message = str(body["code"]), str(body["message"])
        except (ValueError, KeyError, TypeError):
            code, message = "unknown", r.text[:200]
        raise ServiceAnswerError(r.status_code, code, message)
    answer: dict[str, Any] = r.json()
    return answer


def frame_parts(parts: list[tuple[str, bytes, str]]) -> list[tuple[str, bytes, str]]:
    """One part per frame: PNG parts as they are, an .npy/.npz stack split into .npy frames."""
    if all(media == "image/png" for _, _, media in parts):
        return parts
    name, data, _ = parts[0]
    loaded = np.load(io.BytesIO(data), allow_pickle=False)
    stack = loaded["depth"] if name.endswith(".npz") else loaded
    out = []
    for i, frame in enumerate(np.asarray(stack)):
        buf = io.BytesIO()
        np.save(buf, frame[None])
        out.append((f"frame-{i:04d}.npy", buf.getvalue(), "application/octet-stream"))
    return out


class GarmentSession:
    """One open session (`GarmentClient.open_session`): add frames, read the answer so far."""

    def __init__(self, client: GarmentClient, info: dict[str, Any]) -> None:
        self.client, self.info = client, info
        self.session_id: str = info["session_id"]

    def add_frames(
        self,
        depth_parts: list[tuple[str, bytes, str]],
        T_world_gripper: list[Any],
        T_world_camera: list[Any] | None = None,
    ) -> dict[str, Any]:
        """Send frames (one .npy stack part, or one PNG part per frame) with their gripper
        poses; the answer so far (label, probabilities, settled, n_views, ...)."""
        meta: dict[str, Any] = {"T_world_gripper": T_world_gripper}
        if T_world_camera is not None:
            meta["T_world_camera"] = T_world_camera
        files = [("depth", part) for part in depth_parts]
        url = f"{self.client.url}/v1/sessions/{self.session_id}/frames"
        return _raise_for_answer(
            self.client.http.post(url, data={"meta": json.dumps(meta)}, files=files)
        )

    def close(self) -> dict[str, Any]:
        url = f"{self.client.url}/v1/sessions/{self.session_id}"
        return _raise_for_answer(self.client.http.delete(url))

    def __enter__(self) -> GarmentSession:
        return self

    def __exit__(self, *_: object) -> None:
        with contextlib.suppress(ServiceAnswerError):  # already closed, or expired
            self.close()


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
        return _raise_for_answer(r)

    def open_session(self, meta: str | dict[str, Any]) -> GarmentSession:
        """Open a session with a capture's meta (its T_world_gripper, if any, is left out: the
        frames bring theirs; a per-frame T_world_camera means a moving camera)."""
        spec = json.loads(meta) if isinstance(meta, str) else dict(meta)
        spec.pop("T_world_gripper", None)
        camera = spec.get("T_world_camera")
        if _is_pose_list(camera):
            spec.pop("T_world_camera")
        r = self.http.post(f"{self.url}/v1/sessions", json=spec)
        return GarmentSession(self, _raise_for_answer(r, ok=(201,)))

    def stream_path(
        self,
        path: Path,
        batch: int = 1,
        until_settled: bool = True,
        confidence_threshold: float | None = None,
    ) -> list[dict[str, Any]]:
        """Send a capture from disk through a session, `batch` frames a request, stopping once
        the answer is settled (or after every frame); every answer, in order."""
        meta_text, parts = load_capture(path)
        meta = json.loads(meta_text)
        if confidence_threshold is not None:
            meta["confidence_threshold"] = confidence_threshold
        frames = frame_parts(parts)
        grippers = meta["T_world_gripper"]
        camera = meta.get("T_world_camera")
        moving = _is_pose_list(camera)
        answers = []
        with self.open_session(meta) as session:
            for start in range(0, len(frames), batch):
                stop = min(start + batch, len(frames))
                answers.append(session.add_frames(
                    _stack_parts(frames[start:stop]), grippers[start:stop],
                    camera[start:stop] if moving else None))  # fmt: skip
                if until_settled and answers[-1]["settled"]:
                    break
        return answers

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


def _is_pose_list(value: Any) -> bool:
    """A list of poses (per frame), not one 4x4 matrix nor one {position, orientation}."""
    return (
        isinstance(value, list)
        and bool(value)
        and (
            isinstance(value[0], dict)
            or (isinstance(value[0], list) and isinstance(value[0][0], list))
        )
    )


def _stack_parts(parts: list[tuple[str, bytes, str]]) -> list[tuple[str, bytes, str]]:
    """PNG frames as they are; .npy frames joined into one stack part."""
    if all(media == "image/png" for _, _, media in parts):
        return parts
    stack = np.concatenate([np.load(io.BytesIO(data)) for _, data, _ in parts])
    buf = io.BytesIO()
    np.save(buf, stack)
    return [("depth.npy", buf.getvalue(), "application/octet-stream")]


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
    ap.add_argument("--stream", type=int, default=0, metavar="K",
                    help="send each capture through a session, K frames a request, and stop "
                    "once the answer is settled")  # fmt: skip
    a = ap.parse_args(argv)
    client = GarmentClient(a.url, a.timeout, http)
    failures = 0
    many = len(a.captures) > 1 and not a.json
    for i, path in enumerate(a.captures, 1):
        try:
            if a.stream:
                steps = client.stream_path(path, a.stream, True, a.confidence_threshold)
                for step in steps[:-1] if not a.json else []:
                    print(f"{path}: {step['n_views']} views, {step['turn_deg']:.0f} deg: "
                          f"{step['label']}", file=sys.stderr)  # fmt: skip
                answer = steps[-1]
            else:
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
                if "settled" in answer:
                    unsure += (f" after {answer['n_views']} views"
                               + (", settled" if answer["settled"] else ""))  # fmt: skip
                chart = bar_chart(answer["probabilities"] or {"(none yet)": 0.0})
                print(f"{path}: {answer['label']}{unsure}\n{chart}")
        if many:
            _progress(i, len(a.captures))
    return 2 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
