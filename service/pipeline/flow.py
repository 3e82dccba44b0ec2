"""The one pipeline: capture -> segment -> fuse -> sample -> neighbours -> encode -> classify.

Each step is a module of this package; this one composes them. Training (in model_export) and
serving call these same functions.
"""

from __future__ import annotations

import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from service.errors import EmptyPointCloud, EmptyRegion
from service.pipeline.capture import Capture
from service.pipeline.descriptors import describe
from service.pipeline.fusion import FusionConfig, fuse_crops, gravity_frame_poses
from service.pipeline.neighbours import knn_indices
from service.pipeline.refine import RefineReport, RefineSettings, refine_poses
from service.pipeline.sampling import sample_cloud
from service.pipeline.segment import Crop, Region, segment_frame
from service.pipeline.support import SupportSettings, cut_support, find_support_planes

if TYPE_CHECKING:
    from service.pipeline.classifier import GarmentClassifier
    from service.pipeline.encoder import OnnxEncoder

PIPELINE_VERSION = 1


SEGMENT_THREADS = max(1, int(os.environ.get("GARMENT_SEGMENT_THREADS", "2")))
SEGMENT_IN_PARALLEL_FROM = 4  # frames; fewer are not worth a thread hand-off
_POOL: list[ThreadPoolExecutor] = []
_POOL_LOCK = threading.Lock()


def _segment_pool() -> ThreadPoolExecutor:
    with _POOL_LOCK:
        if not _POOL:
            _POOL.append(ThreadPoolExecutor(SEGMENT_THREADS, thread_name_prefix="segment"))
        return _POOL[0]


@dataclass(frozen=True)
class Preprocessing:
    """Every parameter between the depth frames and the network input; stored in bundle.json."""

    n_points: int = 1024
    k: int = 8
    voxel_size_m: float = FusionConfig.voxel_size_m
    sdf_trunc_m: float = FusionConfig.sdf_trunc_m
    sampling_seed: int = 0
    min_fused_points: int = 64
    region: Region = field(default_factory=Region)
    support: SupportSettings = field(default_factory=SupportSettings)
    # Hand-made descriptors appended to the encoder's feature (`pipeline.descriptors`).
    descriptors: tuple[str, ...] = ()
    pipeline_version: int = PIPELINE_VERSION

    @property
    def fusion(self) -> FusionConfig:
        return FusionConfig(voxel_size_m=self.voxel_size_m, sdf_trunc_m=self.sdf_trunc_m)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, raw: dict[str, Any]) -> Preprocessing:
        raw = dict(raw)
        region = Region(**raw.pop("region", {}))
        support = SupportSettings(**raw.pop("support", {}))
        descriptors = tuple(raw.pop("descriptors", ()))
        return cls(region=region, support=support, descriptors=descriptors, **raw)


@dataclass
class Timings:
    """Milliseconds spent per stage."""

    ms: dict[str, float] = field(default_factory=dict)

    def stage(self, name: str, start: float) -> float:
        now = time.perf_counter()
        self.ms[name] = round((now - start) * 1000.0, 3)
        return now


def fuse_capture(
    capture: Capture,
    preprocessing: Preprocessing,
    region: Region | None = None,
    timings: Timings | None = None,
    floor_z_m: float | None = None,
    refine: RefineSettings | None = None,
    refine_report: RefineReport | None = None,
) -> np.ndarray:
    """Segment every frame, cut away support planes (floor, table, wall) and fuse the crops.

    floor_z_m : the floor's world height when the client knows it (else it is searched for).
    refine : before integration, fit one camera-pose correction that brings the views into
        agreement, then each view's swing about the grasp point (`pipeline.refine`; None: the
        reported poses as they are); refine_report says what it did.

    Returns
    -------
    (M, 3) float32, metres, gravity-aligned gripper frame (origin at the gripper, z up).
    """
    timings = timings or Timings()
    crops = segment_capture(capture, region or preprocessing.region, timings)
    return fuse_segmented(crops, capture.T_world_camera, capture.T_world_gripper, preprocessing,
                          timings, floor_z_m, refine, refine_report)  # fmt: skip


def segment_capture(
    capture: Capture, region: Region, timings: Timings | None = None
) -> list[Crop | None]:
    """Each frame's crop of the region below the gripper (None where nothing is in it); every
    frame on its own, so a session can segment frames as they arrive."""
    t = time.perf_counter()
    frames = zip(capture.depth_m, capture.T_world_camera, capture.T_world_gripper, strict=True)

    def one(frame: tuple[np.ndarray, np.ndarray, np.ndarray]) -> Crop | None:
        return segment_frame(frame[0], capture.intrinsics, frame[1], frame[2], region)

    # Frames are independent until integration: both cores segment them (numpy releases the
    # GIL in its array work), in order, each frame the same bits as alone.
    if capture.n_frames >= SEGMENT_IN_PARALLEL_FROM:
        crops = list(_segment_pool().map(one, frames))
    else:
        crops = [one(f) for f in frames]
    if timings is not None:
        timings.stage("segment", t)
    return crops


def fuse_segmented(
    crops: list[Crop | None],
    T_world_camera: np.ndarray,
    T_world_gripper: np.ndarray,
    preprocessing: Preprocessing,
    timings: Timings | None = None,
    floor_z_m: float | None = None,
    refine: RefineSettings | None = None,
    refine_report: RefineReport | None = None,
) -> np.ndarray:
    """Support planes found over all the crops and cut away, then the crops fused: the second
    half of `fuse_capture`, shared with the session route (`pipeline.session`)."""
    timings = timings or Timings()
    t = time.perf_counter()
    planes = find_support_planes(crops, floor_z_m, preprocessing.support)
    crops = [cut_support(c, planes, preprocessing.support.margin_m) for c in crops]
    if all(c is None for c in crops):
        raise EmptyRegion(
            "no valid depth pixel lies inside the region below the gripper (or all of them lie "
            "on the floor, a table or a wall); check the poses, the depth unit and the region."
        )
    t = timings.stage("support", t)
    T_G_camera = gravity_frame_poses(T_world_camera, T_world_gripper)
    if refine is not None:
        T_G_camera = refine_poses(crops, T_world_camera, T_G_camera, refine, refine_report)
        t = timings.stage("refine", t)
    points = fuse_crops(crops, T_G_camera, preprocessing.fusion)
    timings.stage("fuse", t)
    if points.shape[0] < preprocessing.min_fused_points:
        raise EmptyPointCloud(
            f"fusion produced {points.shape[0]} surface points; at least "
            f"{preprocessing.min_fused_points} are needed to classify."
        )
    return points


def network_input(
    points: np.ndarray, preprocessing: Preprocessing, seed: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Sample, normalise and find neighbours: the encoder's two inputs for one cloud.

    Parameters
    ----------
    points : (M, 3) float32, metres, gravity-aligned frame.

    Returns
    -------
    (n, 3) float32 unit-ball points and (n, k) int64 neighbour indices.
    """
    rng = np.random.default_rng(preprocessing.sampling_seed if seed is None else seed)
    sampled = sample_cloud(points, preprocessing.n_points, rng)
    return sampled, knn_indices(sampled, preprocessing.k)


def cloud_feature(
    points: np.ndarray,
    encoder: OnnxEncoder,
    preprocessing: Preprocessing,
    timings: Timings | None = None,
) -> np.ndarray:
    """The classifier's input for a fused cloud: (M, 3) float32 metres -> (512 + D,) float32,
    the encoder's feature followed by the bundle's descriptors (D = 0 when it names none)."""
    timings = timings or Timings()
    t = time.perf_counter()
    sampled, knn = network_input(points, preprocessing)
    t = timings.stage("sample_knn", t)
    feature = encoder.features(sampled[None], knn[None])[0]
    t = timings.stage("encode", t)
    if not preprocessing.descriptors:
        return feature
    extra = describe(points, preprocessing.descriptors, preprocessing.sampling_seed)
    timings.stage("describe", t)
    return np.concatenate([feature, extra])


@dataclass(frozen=True)
class Prediction:
    """The answer for one cloud: the top class, every class's probability, the cloud's size."""

    label: str
    probabilities: dict[str, float]
    n_points: int


def classify_cloud(
    points: np.ndarray,
    encoder: OnnxEncoder,
    classifier: GarmentClassifier,
    preprocessing: Preprocessing,
    timings: Timings | None = None,
) -> Prediction:
    """Feature, then class probabilities, of a fused cloud: (M, 3) float32 metres."""
    timings = timings or Timings()
    feature = cloud_feature(points, encoder, preprocessing, timings)
    t = time.perf_counter()
    proba = classifier.probabilities(feature[None])[0]
    timings.stage("classify", t)
    classes = classifier.classes
    return Prediction(
        label=classes[int(np.argmax(proba))],
        probabilities={c: float(p) for c, p in zip(classes, proba, strict=True)},
        n_points=int(points.shape[0]),
    )
