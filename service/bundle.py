"""The model bundle: encoder.onnx, classifier.joblib and bundle.json, checked before loading."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from service.errors import BundleError
from service.pipeline.classifier import GarmentClassifier
from service.pipeline.encoder import OnnxEncoder
from service.pipeline.flow import PIPELINE_VERSION, Preprocessing

MANIFEST = "bundle.json"
REQUIRED_FILES = ("encoder.onnx", "classifier.joblib")


def sha256_file(path: Path) -> str:
    with path.open("rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


@dataclass(frozen=True)
class Bundle:
    """A loaded, verified bundle."""

    bundle_id: str
    classes: tuple[str, ...]
    preprocessing: Preprocessing
    encoder: OnnxEncoder
    classifier: GarmentClassifier
    manifest: dict[str, Any]


def read_manifest(folder: Path) -> dict[str, Any]:
    path = folder / MANIFEST
    if not path.is_file():
        raise BundleError(f"{MANIFEST} is missing from {folder}.")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise BundleError(f"{MANIFEST} is not valid JSON: {exc}") from exc
    if not isinstance(manifest, dict):
        raise BundleError(f"{MANIFEST} must hold a JSON object.")
    return manifest


def verify_files(folder: Path, manifest: dict[str, Any]) -> None:
    """Check the sha256 of every file the manifest lists; raise naming the first mismatch."""
    hashes = manifest.get("files")
    if not isinstance(hashes, dict):
        raise BundleError(f"{MANIFEST} has no 'files' table of sha256 hashes.")
    for name in REQUIRED_FILES:
        if name not in hashes:
            raise BundleError(f"{MANIFEST} lists no hash for {name}.")
    for name, expected in hashes.items():
        path = folder / name
        if "/" in name or not path.is_file():
            raise BundleError(f"{name} is listed in {MANIFEST} but missing from the bundle.")
        actual = sha256_file(path)
        if actual != expected:
            raise BundleError(
                f"{name} fails its sha256 check: the manifest says {expected}, "
                f"the file hashes to {actual}."
            )


def load_bundle(folder: Path, threads: int = 2) -> Bundle:
    """Verify every hash, then the preprocessing, then load the encoder and the classifier."""
    manifest = read_manifest(folder)
    verify_files(folder, manifest)
    prep_raw = manifest.get("preprocessing")
    if not isinstance(prep_raw, dict):
        raise BundleError(f"{MANIFEST} has no 'preprocessing' object.")
    version = prep_raw.get("pipeline_version")
    if version != PIPELINE_VERSION:
        raise BundleError(
            f"the bundle was made for pipeline version {version}, this service runs "
            f"{PIPELINE_VERSION}."
        )
    try:
        preprocessing = Preprocessing.from_dict(prep_raw)
    except (TypeError, ValueError) as exc:
        raise BundleError(
            f"the bundle's preprocessing does not match this pipeline: {exc}"
        ) from exc
    classes = manifest.get("classes")
    if not isinstance(classes, list) or not all(isinstance(c, str) for c in classes):
        raise BundleError(f"{MANIFEST} must name its classes as a list of strings.")
    encoder = OnnxEncoder(folder / "encoder.onnx", threads=threads)
    if encoder.k != preprocessing.k:
        raise BundleError(
            f"encoder.onnx expects k={encoder.k} neighbours, the manifest says {preprocessing.k}."
        )
    classifier = GarmentClassifier.load(folder / "classifier.joblib", tuple(classes))
    return Bundle(
        bundle_id=str(manifest.get("bundle_id", folder.name)),
        classes=tuple(classes),
        preprocessing=preprocessing,
        encoder=encoder,
        classifier=classifier,
        manifest=manifest,
    )
