"""The one pipeline: capture -> segment -> fuse -> sample -> neighbours -> encode -> classify.

Each step is a module of this package; this one composes them. Training (in model_export) and
serving call these same functions.
"""

from __future__ import annotations

import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from service.errors import EmptyPointCloud, EmptyRegion
from service.pipeline.capture import Capture
from service.pipeline.descriptors import describe
from service.pipeline.fusion import FusionConfig, fuse_crops, gravity_frame_poses
from service.pipeline.neighbours import knn_indices
from service.pipeline.refine import RefineReport, RefineSettings, refine_poses
from service.pipeline.sampling import sample_cloud
from service.pipeline.segment import Crop, PlaneCut, Region, segment_frame_tested
from service.pipeline.support import (
    Plane,
    SupportSettings,
    cut_support,
    find_support_planes,
    plane_rows,
    pooled_frames,
    search_support_planes,
)

if TYPE_CHECKING:
    from service.pipeline.classifier import GarmentClassifier
    from service.pipeline.encoder import OnnxEncoder

PIPELINE_VERSION = 1


SEGMENT_THREADS = max(1, int(os.environ.get("GARMENT_SEGMENT_THREADS", "2")))
SEGMENT_IN_PARALLEL_FROM = 4  # frames; fewer are not worth a thread hand-off
_POOL: list[ThreadPoolExecutor] = []
_POOL_LOCK = threading.Lock()


def _segment_pool() -> ThreadPoolExecutor:
    """The threads that segment a request's frames side by side, make the encoder's draws side
    by side and compute the two halves of the FPFH passes, of the fusion's integration and
    extraction, and of pose refinement's views and matches. Callers wait on what they submit,
    so nothing running on these threads may submit to them."""
    with _POOL_LOCK:
        if not _POOL:
            _POOL.append(ThreadPoolExecutor(SEGMENT_THREADS, thread_name_prefix="segment"))
        return _POOL[0]


# Each draw is one more cloud through the encoder a request (about 10 ms on the 2 cores).
MAX_TEST_TIME_SAMPLES = 16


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
    # Test-time sampling: the encoder's feature averaged over this many draws of the cloud
    # (seeds sampling_seed, sampling_seed + 1, ...), the i-th turned by i / n of a turn about
    # the vertical when test_time_turns is set (`encoder_feature`). 1: one draw, as trained.
    test_time_samples: int = 1
    test_time_turns: bool = False
    pipeline_version: int = PIPELINE_VERSION

    def __post_init__(self) -> None:
        # A bundle naming an impossible count is refused when it loads, not at a request.
        n = self.test_time_samples
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_TEST_TIME_SAMPLES:
            raise ValueError(
                f"test_time_samples must be a whole number from 1 to {MAX_TEST_TIME_SAMPLES}, "
                f"not {n!r}"
            )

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
    region = region or preprocessing.region
    crops, planes = segment_and_cut(capture, region, preprocessing.support, floor_z_m, timings)
    if refine is None or not refine.resegment or all(c is None for c in crops):
        return fuse_segmented(crops, capture.T_world_camera, capture.T_world_gripper,
                              preprocessing, timings, floor_z_m, refine, refine_report,
                              planes)  # fmt: skip
    report = refine_report if refine_report is not None else RefineReport()
    t = time.perf_counter()
    T_G_camera = gravity_frame_poses(capture.T_world_camera, capture.T_world_gripper)
    posed = refine_poses(crops, capture.T_world_camera, T_G_camera, refine, report,
                         _segment_pool().map)  # fmt: skip
    t = timings.stage("refine", t)
    if report.applied:
        # The region below the gripper and the support planes were placed with the reported
        # poses: segment again at the corrected ones (the refined poses stay as fitted, the
        # same as T_G_camera at the corrected poses, with each view's swing).
        moved = replace(capture, T_world_camera=capture.T_world_camera @ report.correction)
        crops, planes = segment_and_cut(moved, region, preprocessing.support, floor_z_m)
        report.resegmented = True
        timings.stage("resegment", t)
    return fuse_segmented(crops, capture.T_world_camera, capture.T_world_gripper, preprocessing,
                          timings, floor_z_m, None, None, planes, T_G_camera=posed)  # fmt: skip


def _segment_frames(
    capture: Capture, region: Region, which: list[int], cut: PlaneCut | None = None
) -> list[tuple[Crop | None, bool]]:
    """`segment.segment_frame_tested` of the frames `which`, in that order."""

    def one(i: int) -> tuple[Crop | None, bool]:
        return segment_frame_tested(capture.depth[i], capture.intrinsics,
                                    capture.T_world_camera[i], capture.T_world_gripper[i],
                                    region, cut)  # fmt: skip

    # Frames are independent until integration: both cores segment them (the compiled pass
    # releases the GIL), each frame the same bits as alone. One task a thread, every
    # SEGMENT_THREADS-th frame, rather than one a frame: fewer hand-offs (90 views 84.8 ->
    # 71.0 ms with the support search, 36 views unchanged; measured interleaved).
    if len(which) >= SEGMENT_IN_PARALLEL_FROM:
        shares = [which[k::SEGMENT_THREADS] for k in range(SEGMENT_THREADS)]
        done = list(_segment_pool().map(lambda share: [one(i) for i in share], shares))
        out: list[tuple[Crop | None, bool]] = [(None, False)] * len(which)
        for k, segmented in enumerate(done):
            out[k::SEGMENT_THREADS] = segmented
        return out
    return [one(i) for i in which]


def segment_capture(
    capture: Capture, region: Region, timings: Timings | None = None
) -> list[Crop | None]:
    """Each frame's crop of the region below the gripper (None where nothing is in it); every
    frame on its own, so a session can segment frames as they arrive."""
    t = time.perf_counter()
    crops = [crop for crop, _ in _segment_frames(capture, region, list(range(capture.n_frames)))]
    if timings is not None:
        timings.stage("segment", t)
    return crops


def segment_and_cut(
    capture: Capture,
    region: Region,
    support: SupportSettings,
    floor_z_m: float | None = None,
    timings: Timings | None = None,
) -> tuple[list[Crop | None], list[Plane]]:
    """Every frame's crop with the support planes cut away, and the planes: the same bits as
    `segment_capture`, `find_support_planes` over its crops and `cut_support` of each (the
    reference path, which sessions take and `fuse_segmented` runs when given no planes).

    Faster: the planes are searched for on the crops of the frames the search pools, segmented
    first; then every frame's region points are cut in the compiled pass before its crop is
    built (the pooled frames segmented once more), so no crop holding the floor and the wall is
    cut again in numpy. That holds the
    reference's bits while every frame keeps a pixel in the region (the pooled frames and the
    wrist axis are then those of all frames); when one does not, the reference path runs
    instead.
    """
    t = time.perf_counter()
    n = capture.n_frames
    margin = support.margin_m
    seconds_segment = seconds_support = 0.0
    picks: list[int] = []
    first: list[tuple[Crop | None, bool]] = []
    planes: list[Plane] | None = None
    if support.enabled:
        picks = pooled_frames(n, support)
        first = _segment_frames(capture, region, picks)
        seconds_segment = time.perf_counter() - t
        if all(in_region for _, in_region in first):
            t_search = time.perf_counter()
            origins_xy = np.ascontiguousarray(capture.T_world_gripper[:, :2, 3])
            planes = search_support_planes([c for c, _ in first if c is not None], origins_xy,
                                           floor_z_m, support)  # fmt: skip
            seconds_support = time.perf_counter() - t_search
    else:
        planes = search_support_planes([], np.zeros((0, 2)), floor_z_m, support)
    crops: list[Crop | None] | None = None
    if planes is not None:
        found = planes

        def cut(origin: np.ndarray) -> np.ndarray:
            return plane_rows(found, origin, margin)

        t_rest = time.perf_counter()
        # The pooled frames are segmented again with the cut (the compiled pass, the same
        # bits as cutting their crops, and faster than `cut_support` of each); the others once.
        pooled = set(picks)
        again = list(range(n)) if found else [i for i in range(n) if i not in pooled]
        tested = dict(zip(again, _segment_frames(capture, region, again, cut if found else None),
                          strict=True))  # fmt: skip
        for i, (crop, _) in zip(picks, first, strict=True):
            if i not in tested:
                tested[i] = (crop, True)
        if all(in_region for _, in_region in tested.values()) or not support.enabled:
            crops = [tested[i][0] for i in range(n)]
        seconds_segment += time.perf_counter() - t_rest
    if crops is None or planes is None:
        # A frame kept nothing in the region: the pooled frames differ, take the reference path.
        t_ref = time.perf_counter()
        reference = segment_capture(capture, region)
        seconds_segment += time.perf_counter() - t_ref
        t_search = time.perf_counter()
        planes = find_support_planes(reference, floor_z_m, support)
        crops = [cut_support(c, planes, margin) for c in reference]
        seconds_support += time.perf_counter() - t_search
    if timings is not None:
        timings.ms["segment"] = round(seconds_segment * 1000.0, 3)
        timings.ms["support"] = round(seconds_support * 1000.0, 3)
    return crops, planes


def fuse_segmented(
    crops: list[Crop | None],
    T_world_camera: np.ndarray,
    T_world_gripper: np.ndarray,
    preprocessing: Preprocessing,
    timings: Timings | None = None,
    floor_z_m: float | None = None,
    refine: RefineSettings | None = None,
    refine_report: RefineReport | None = None,
    planes: list[Plane] | None = None,
    T_G_camera: np.ndarray | None = None,
) -> np.ndarray:
    """Support planes found over all the crops and cut away, then the crops fused: the second
    half of `fuse_capture`, shared with the session route (`pipeline.session`). Given the
    `planes`, the crops have been cut already (`segment_and_cut`); given `T_G_camera`, the
    poses have been refined already and are fused as they are."""
    timings = timings or Timings()
    t = time.perf_counter()
    if planes is None:
        planes = find_support_planes(crops, floor_z_m, preprocessing.support)
        crops = [cut_support(c, planes, preprocessing.support.margin_m) for c in crops]
        t = timings.stage("support", t)
    if all(c is None for c in crops):
        raise EmptyRegion(
            "no valid depth pixel lies inside the region below the gripper (or all of them lie "
            "on the floor, a table or a wall); check the poses, the depth unit and the region."
        )
    if T_G_camera is None:
        T_G_camera = gravity_frame_poses(T_world_camera, T_world_gripper)
    if refine is not None:
        T_G_camera = refine_poses(crops, T_world_camera, T_G_camera, refine, refine_report,
                                  _segment_pool().map)  # fmt: skip
        t = timings.stage("refine", t)
    points = fuse_crops(crops, T_G_camera, preprocessing.fusion, _segment_pool().map)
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


def encoder_input(
    points: np.ndarray, preprocessing: Preprocessing
) -> tuple[np.ndarray, np.ndarray]:
    """The encoder's batch for a fused cloud ((M, 3) float32 metres): `test_time_samples`
    draws (`network_input`), seeded in turn and, with `test_time_turns`, the i-th turned by
    2 pi i / n about the vertical (the unit ball's z); (n, N, 3) float32 points and their
    (n, N, k) neighbour indices."""
    n = preprocessing.test_time_samples
    seeds = [preprocessing.sampling_seed + i for i in range(n)]

    def draw(seed: int) -> tuple[np.ndarray, np.ndarray]:
        return network_input(points, preprocessing, seed)

    # The draws are independent and the neighbour search releases the GIL: both cores draw,
    # each draw the same bits as alone.
    draws = list(_segment_pool().map(draw, seeds)) if n > 1 else [draw(s) for s in seeds]
    sampled = np.stack([d[0] for d in draws])
    if preprocessing.test_time_turns:
        angle = 2 * np.pi * np.arange(n) / n
        c, s = np.cos(angle), np.sin(angle)
        x, y = sampled[..., 0], sampled[..., 1]
        sampled = np.stack([c[:, None] * x - s[:, None] * y, s[:, None] * x + c[:, None] * y,
                            sampled[..., 2]], -1).astype(np.float32)  # fmt: skip
        sampled[0] = draws[0][0]  # no turn: the very bits of one draw
    return sampled, np.stack([d[1] for d in draws])


def encoder_feature(
    points: np.ndarray,
    encoder: OnnxEncoder,
    preprocessing: Preprocessing,
    timings: Timings | None = None,
) -> np.ndarray:
    """The encoder's (512,) float32 feature of a fused cloud ((M, 3) float32 metres): of one
    draw, or the mean over the draws of `encoder_input`, encoded as one batch."""
    timings = timings or Timings()
    t = time.perf_counter()
    sampled, knn = encoder_input(points, preprocessing)
    t = timings.stage("sample_knn", t)
    features = encoder.features(sampled, knn)
    timings.stage("encode", t)
    n = preprocessing.test_time_samples
    return features[0] if n == 1 else features.mean(0, dtype=np.float64).astype(np.float32)


def cloud_feature(
    points: np.ndarray,
    encoder: OnnxEncoder,
    preprocessing: Preprocessing,
    timings: Timings | None = None,
) -> np.ndarray:
    """The classifier's input for a fused cloud: (M, 3) float32 metres -> (512 + D,) float32,
    the encoder's feature followed by the bundle's descriptors (D = 0 when it names none)."""
    timings = timings or Timings()
    feature = encoder_feature(points, encoder, preprocessing, timings)
    if not preprocessing.descriptors:
        return feature
    # In turn, not side by side: the encoder (ONNX Runtime) and the descriptors each take both
    # cores; beside each other both ran slower (the draws, the encoder and the descriptors of a
    # scene: 55-57 ms in turn, 60-65 ms side by side, measured with open3d's FPFH).
    t = time.perf_counter()
    extra = describe(
        points, preprocessing.descriptors, preprocessing.sampling_seed, _segment_pool().map
    )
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
