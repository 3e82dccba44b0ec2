"""Render and fuse replica configurations into a resumable cache of fused clouds.

Every configuration is re-rendered from its stored mesh (`model_export.datasets.store`) and fused
exactly as the service fuses an upload (`service.pipeline.flow.fuse_capture`). One file per
configuration under ``data/cache/fused/{capture tag}/{dataset}/{index}.npz`` holds:

- ``points_gravity_m`` (M, 3) float16, metres, gravity-aligned gripper frame;
- ``view_depth_m`` (V, S, S) float16: every view's segmented depth, cropped to the garment,
  resized to S x S and shifted by its median (metres, NaN = no garment), for `depth_cnn`;
- ``render_s``, ``fuse_s``, ``distance_m`` (the camera distance actually used, NaN when the
  replica's own framing rule chose it).
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
import time
import warnings
from collections import defaultdict
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from model_export.datasets.store import ReplicaConfig, load_mesh, render_config
from model_export.sensor.render import render_capture
from model_export.sensor.rig import sample_rig
from service.errors import ClientError
from service.pipeline.capture import Capture
from service.pipeline.flow import Preprocessing, fuse_capture
from service.pipeline.segment import Region, segment_frame
from service.pipeline.support import SupportSettings, cut_support, find_support_planes

DEFAULT_CACHE = Path("data/cache/fused")


# The code that decides what a cached entry holds: a change to any of it (the sensor model, say)
# must not be answered from a stale cache.
_PACKAGES = Path(__file__).resolve().parents[2]
_RENDER_SOURCES = (
    "model_export/sensor/*.py",
    "model_export/datasets/garment_set.py",
    "model_export/datasets/store.py",
    "model_export/evaluation/clouds.py",
    "service/pipeline/segment.py",
    "service/pipeline/fusion.py",
    "service/pipeline/surface.py",
    "service/pipeline/compiled.py",
    "service/pipeline/flow.py",
    "service/pipeline/support.py",
)


def _renderer_digest() -> str:
    digest = hashlib.sha256()
    for pattern in _RENDER_SOURCES:
        for path in sorted(_PACKAGES.glob(pattern)):
            digest.update(path.read_bytes())
    return digest.hexdigest()[:12]


@dataclass(frozen=True)
class CaptureSettings:
    """How a stored configuration is re-rendered.

    ``views_stride`` keeps every S-th view of a turn (n_views // S equal wrist steps);
    ``distance_m`` fixes the camera's distance (None: the replica's framing rule draws it);
    ``crop_px`` is the side of the per-view depth crops kept for the depth-image classifier.
    """

    views_stride: int = 1
    width_px: int = 640
    height_px: int = 480
    distance_m: float | None = None
    crop_px: int = 64

    def tag(self, preprocessing: Preprocessing) -> str:
        """A folder name that changes with the settings, the preprocessing or the code."""
        raw = json.dumps([asdict(self), preprocessing.to_dict(), _renderer_digest()],
                         sort_keys=True)  # fmt: skip
        digest = hashlib.sha256(raw.encode()).hexdigest()[:8]
        framing = "framed" if self.distance_m is None else f"d{self.distance_m:.2f}m"
        return f"{self.width_px}x{self.height_px}-stride{self.views_stride}-{framing}-{digest}"


def adapted(config: ReplicaConfig, settings: CaptureSettings) -> ReplicaConfig:
    """The configuration with the settings' view count and resolution."""
    n_views = max(1, config.n_views // settings.views_stride)
    return replace(config, n_views=n_views, width=settings.width_px, height=settings.height_px)


def render_at_distance(config: ReplicaConfig, root: Path, distance_m: float) -> tuple:
    """Render with the camera placed distance_m from the wrist axis (pushed back if needed).

    `sample_rig` raises the distance in 5 cm steps until the swept cylinder of the garment
    fits the image, so the distance used is returned with the capture. The garment extent is
    measured as `model_export.sensor.render.frame_and_render` measures it.

    Returns
    -------
    (Capture, distance used in metres).
    """
    vertices, faces = load_mesh(config, root)
    rng = np.random.default_rng(config.rig_seed)
    rig = sample_rig(
        rng,
        n_views=config.n_views,
        width=config.width,
        height=config.height,
        distance_range_m=(distance_m, distance_m),
        garment_length_m=float(max(0.2, -vertices[:, 2].min())),
        garment_radius_m=float(max(0.1, np.sqrt((vertices[:, :2] ** 2).sum(1)).max())),
    )
    return render_capture(vertices, faces, rig, rng), rig.distance_m


def view_crops(
    capture: Capture, region: Region, crop_px: int, support: SupportSettings | None = None
) -> np.ndarray:
    """Every view's segmented depth, cropped square around the garment and resized.

    Returns
    -------
    (V, crop_px, crop_px) float16, metres relative to the view's median garment depth;
    NaN where no garment pixel is (a whole view is NaN when the region is empty there).
    """
    out = np.full((capture.n_frames, crop_px, crop_px), np.nan, dtype=np.float16)
    crops = [
        segment_frame(d, capture.intrinsics, Tc, Tg, region)
        for d, Tc, Tg in zip(
            capture.depth_m, capture.T_world_camera, capture.T_world_gripper, strict=True
        )
    ]
    # The same support planes as fusion cuts (none in a clear cell).
    support = support or SupportSettings()
    planes = find_support_planes(crops, None, support)
    for i, crop in enumerate(cut_support(c, planes, support.margin_m) for c in crops):
        if crop is None:
            continue
        image = crop.depth_m
        vv, uu = np.nonzero(image > 0)
        side = int(max(vv.max() - vv.min(), uu.max() - uu.min())) + 1
        cv, cu = 0.5 * (vv.max() + vv.min()), 0.5 * (uu.max() + uu.min())
        # Nearest-neighbour resampling: averaging would blend garment and background depths.
        grid = (np.arange(crop_px) + 0.5) * side / crop_px - 0.5 * side
        rows = np.round(cv + grid).astype(int)
        cols = np.round(cu + grid).astype(int)
        h, w = image.shape
        inside = (rows[:, None] >= 0) & (rows[:, None] < h) & (cols >= 0) & (cols < w)
        z = image[np.clip(rows, 0, h - 1)[:, None], np.clip(cols, 0, w - 1)]
        z = np.where(inside & (z > 0), z, np.nan)
        out[i] = (z - np.median(image[vv, uu])).astype(np.float16)
    return out


def _entry_path(cache_dir: Path, config: ReplicaConfig) -> Path:
    return cache_dir / config.dataset / f"{config.index:04d}.npz"


def fuse_config(
    config: ReplicaConfig,
    root: Path,
    settings: CaptureSettings,
    preprocessing: Preprocessing,
) -> dict[str, Any]:
    """Render one configuration as the settings say and fuse it with the service pipeline."""
    started = time.perf_counter()
    c = adapted(config, settings)
    if settings.distance_m is None:
        capture, distance_m = render_config(c, root), float("nan")
    else:
        capture, distance_m = render_at_distance(c, root, settings.distance_m)
    rendered = time.perf_counter()
    points = fuse_capture(capture, preprocessing)
    fused = time.perf_counter()
    crops = view_crops(capture, preprocessing.region, settings.crop_px, preprocessing.support)
    return {
        "points_gravity_m": points.astype(np.float16),
        "view_depth_m": crops,
        "render_s": np.float64(rendered - started),
        "fuse_s": np.float64(fused - rendered),
        "distance_m": np.float64(distance_m),
        "n_views": np.int32(c.n_views),
    }


def _work(args: tuple) -> tuple[int, str | None]:
    config, root, cache_dir, settings, preprocessing = args
    path = _entry_path(cache_dir, config)
    try:
        entry = fuse_config(config, root, settings, preprocessing)
    except ClientError as exc:
        return config.index, f"{config.dataset}/{config.index}: {exc}"
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.stem}.tmp-{os.getpid()}.npz")
    np.savez_compressed(tmp, **entry)
    tmp.replace(path)
    return config.index, None


@dataclass(frozen=True)
class FusedSet:
    """Cached fused clouds of some configurations, in the order asked for (failures dropped)."""

    configs: list[ReplicaConfig]
    clouds: list[np.ndarray]
    view_depth_m: list[np.ndarray]
    render_s: np.ndarray
    fuse_s: np.ndarray
    distance_m: np.ndarray
    n_views: np.ndarray

    @property
    def labels(self) -> np.ndarray:
        return np.array([c.class_name for c in self.configs])

    @property
    def items(self) -> np.ndarray:
        return np.array([c.item_id for c in self.configs])


def fuse_all(
    configs: list[ReplicaConfig],
    root: Path,
    settings: CaptureSettings,
    preprocessing: Preprocessing,
    cache_root: Path = DEFAULT_CACHE,
    workers: int = 2,
) -> FusedSet:
    """Fuse every configuration not yet cached (resumable), then load them all.

    Configurations the pipeline cannot fuse (an empty region at a low resolution, say) are
    dropped with a warning that names them.
    """
    cache_dir = cache_root / settings.tag(preprocessing)
    todo = [c for c in configs if not _entry_path(cache_dir, c).exists()]
    jobs = [(c, root, cache_dir, settings, preprocessing) for c in todo]
    failed: dict[tuple[str, int], str] = {}
    label = f"fuse {settings.width_px}x{settings.height_px}/{settings.views_stride}"
    with tqdm(total=len(jobs), desc=label, unit="config", mininterval=2.0) as bar:
        if workers <= 1 or len(jobs) <= 1:
            results = map(_work, jobs)
            for (index, error), job in zip(results, jobs, strict=True):
                if error:
                    failed[(job[0].dataset, index)] = error
                bar.update(1)
        else:
            # Spawned workers, one per core: the renderer must not inherit threads of its own.
            with multiprocessing.get_context("spawn").Pool(workers) as pool:
                dataset_of = {id(job): job[0].dataset for job in jobs}
                for job, (index, error) in zip(
                    jobs, pool.imap(_work, jobs, chunksize=1), strict=True
                ):
                    if error:
                        failed[(dataset_of[id(job)], index)] = error
                    bar.update(1)
    if failed:
        warnings.warn(
            f"{len(failed)} configurations could not be fused and are left out: "
            + "; ".join(sorted(failed.values())[:5]),
            stacklevel=2,
        )
    kept = [c for c in configs if (c.dataset, c.index) not in failed]
    fields: dict[str, list] = defaultdict(list)
    for c in kept:
        with np.load(_entry_path(cache_dir, c)) as entry:
            for name in entry.files:
                fields[name].append(entry[name])
    return FusedSet(
        configs=kept,
        clouds=[p.astype(np.float32) for p in fields["points_gravity_m"]],
        view_depth_m=fields["view_depth_m"],
        render_s=np.array(fields["render_s"], dtype=np.float64),
        fuse_s=np.array(fields["fuse_s"], dtype=np.float64),
        distance_m=np.array(fields["distance_m"], dtype=np.float64),
        n_views=np.array(fields["n_views"], dtype=np.int64),
    )
