"""Write a model bundle: encoder.onnx, classifier.joblib and bundle.json with hashes."""

from __future__ import annotations

import datetime as dt
import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

import joblib

from model_export.garments.hanging import GARMENT_CLASSES
from service.bundle import MANIFEST, sha256_file
from service.pipeline.flow import Preprocessing


def git_commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            cwd=Path(__file__).parent,
        )
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def write_bundle(
    out_dir: Path,
    encoder_onnx: Path,
    classifier: Any,
    preprocessing: Preprocessing,
    provenance: dict[str, Any],
    bundle_id: str,
    classes: tuple[str, ...] = GARMENT_CLASSES,
) -> Path:
    """Copy the encoder, pickle the classifier, and write the manifest with sha256 of each."""
    out_dir.mkdir(parents=True, exist_ok=True)
    if encoder_onnx.resolve() != (out_dir / "encoder.onnx").resolve():
        shutil.copyfile(encoder_onnx, out_dir / "encoder.onnx")
    joblib.dump(classifier, out_dir / "classifier.joblib", compress=3)
    manifest = {
        "bundle_id": bundle_id,
        "classes": list(classes),
        "preprocessing": preprocessing.to_dict(),
        "provenance": {
            "git_commit": git_commit(),
            "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            **provenance,
        },
        "files": {
            name: sha256_file(out_dir / name) for name in ("encoder.onnx", "classifier.joblib")
        },
    }
    (out_dir / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    return out_dir
