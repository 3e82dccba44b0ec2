"""The captures of the cross-design benchmark, source by source, fused and cached (resumable).

Sources (`SOURCES`), each disjoint from the training items by construction:

- ``train``: the product's own generator (sewn patterns, our XPBD, our rig): the only source
  any model is fitted on;
- ``in_distribution``: other items of the same generator, same rig;
- ``second_rig``: other items of the same generator seen by `model_export.sensor.profiles`
  (other cameras, mounts, rooms, view counts, dropped frames);
- ``second_solver``: other items of the same patterns hung by a second cloth model
  (`model_export.garments.mass_spring`: explicit springs, strain limiting, no self-collision),
  seen by our rig;
- ``rest_shapes``: the second garment family of `model_export.garments.rest_shapes` (3-D rest
  shapes fitted around a mannequin, meshed by marching cubes), hung by our solver, our rig;
- ``foreign_meshes``: the third-party designs of `model_export.datasets.foreign` (TEST ONLY),
  hung by our solver, seen by our rig;
- ``foreign_meshes_second_rig``: the same hung designs seen by the second profile.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from model_export.datasets.captures import hang_config, render_with
from model_export.datasets.foreign import (
    FOREIGN_GRASPS,
    FOREIGN_ROOT,
    ForeignConfig,
    foreign_names,
    hang_foreign,
    load_foreign,
)
from model_export.datasets.garment_set import GarmentConfig
from model_export.evaluation.clouds import view_crops
from model_export.garments.hanging import GARMENT_CLASSES
from model_export.garments.rest_shapes import REST_GRASPS
from service.errors import ClientError
from service.pipeline.capture import Capture
from service.pipeline.flow import Preprocessing, fuse_capture

SOURCES = ("train", "in_distribution", "second_rig", "second_solver", "rest_shapes",
           "foreign_meshes", "foreign_meshes_second_rig")  # fmt: skip
FOREIGN_SOURCES = ("foreign_meshes", "foreign_meshes_second_rig")
ITEM_SEED_BASE = {"train": 510_000, "in_distribution": 520_000, "second_rig": 530_000,
                  "second_solver": 540_000, "rest_shapes": 550_000}  # fmt: skip
OWN_DESIGN_SOURCES = tuple(ITEM_SEED_BASE)
GRASP_CYCLE = ("random", "lowest", "unfolding")


@dataclass(frozen=True)
class Case:
    """One capture of the benchmark: which garment, how it is grasped, which rig sees it."""

    source: str
    garment: GarmentConfig | ForeignConfig
    rig: str  # "product" or "second"
    n_views: int
    seed: int
    solver: str = "xpbd"  # or "mass_spring"
    family: str = "sewn"  # or "rest_shape"

    @property
    def label(self) -> str:
        g = self.garment
        return g.class_name if isinstance(g, GarmentConfig) else g.label

    @property
    def item(self) -> str:
        return self.garment.item_id

    @property
    def key(self) -> str:
        g = self.garment
        if isinstance(g, GarmentConfig):
            return f"{self.source}/{g.item_id}-{g.grasp_mode}-{g.config_seed}"
        return f"{self.source}/{g.name}-{g.grasp_mode}-{g.seed}"


@dataclass(frozen=True)
class Sizes:
    """How many captures each source holds."""

    train_items_per_class: int = 10
    test_items_per_class: int = 5
    configs_per_item: int = 3
    foreign_seeds: int = 4
    n_views: int = 36


def cases(sizes: Sizes, foreign_root: Path | None = None) -> list[Case]:
    """Every capture of the benchmark, in a fixed order."""
    out: list[Case] = []
    for source in OWN_DESIGN_SOURCES:
        per_class = sizes.train_items_per_class if source == "train" else sizes.test_items_per_class
        for ci, cls in enumerate(GARMENT_CLASSES):
            for i in range(per_class):
                item_seed = ITEM_SEED_BASE[source] + 1000 * ci + i
                for j in range(sizes.configs_per_item):
                    springs = source == "second_solver"
                    family = "rest_shape" if source == "rest_shapes" else "sewn"
                    grasps = (
                        GRASP_CYCLE
                        if source in ("train", "in_distribution", "second_rig")
                        else REST_GRASPS
                    )
                    g = GarmentConfig(cls, item_seed, grasps[j % len(grasps)], config_seed=j,
                                      n_views=sizes.n_views)  # fmt: skip
                    rig = "second" if source == "second_rig" else "product"
                    solver = "mass_spring" if springs else "xpbd"
                    out.append(
                        Case(source, g, rig, sizes.n_views, item_seed * 10 + j, solver, family)
                    )
    root = foreign_root or FOREIGN_ROOT
    for name in foreign_names(root):
        label = load_foreign(name, root).label
        for grasp in FOREIGN_GRASPS:
            for s in range(sizes.foreign_seeds):
                f = ForeignConfig(name, label, grasp, seed=s)
                for source, rig in zip(FOREIGN_SOURCES, ("product", "second"), strict=True):
                    out.append(Case(source, f, rig, sizes.n_views, seed=1000 * s + 7))
    return out


def hang_case(case: Case, foreign_root: Path | None) -> tuple[np.ndarray, np.ndarray]:
    """The case's garment hung by its solver: gripper-frame vertices and faces."""
    if isinstance(case.garment, ForeignConfig):
        hung = hang_foreign(case.garment, foreign_root or FOREIGN_ROOT)
        return hung.vertices_gripper_m, hung.faces
    return hang_config(case.garment, case.solver, case.family)


def capture_rng(case: Case) -> np.random.Generator:
    """The generator that draws the case's rig, arm jitter and sensor noise."""
    return np.random.default_rng([case.seed, SOURCES.index(case.source)])


def make_capture(case: Case, foreign_root: Path | None) -> tuple[Capture, str]:
    """Hang and render one case with its rig; the capture and the camera's name."""
    v, faces = hang_case(case, foreign_root)
    return render_with(case.rig, v, faces, case.n_views, capture_rng(case))


def make_entry(case: Case, prep: Preprocessing, foreign_root: Path | None) -> dict[str, Any]:
    """One case hung, rendered and fused: its cloud and per-view depth crops."""
    capture, camera = make_capture(case, foreign_root)
    points = fuse_capture(capture, prep)
    return {
        "points_gravity_m": points.astype(np.float16),
        "view_depth_m": view_crops(capture, prep.region, 64, prep.support),
        "camera": np.array(camera),
        "n_views": np.int32(capture.n_frames),
    }


_PACKAGES = Path(__file__).resolve().parents[2]
_SOURCES_OF_A_CAPTURE = ("model_export/garments/*.py", "model_export/sensor/*.py",
                         "model_export/datasets/foreign.py", "model_export/datasets/captures.py",
                         "model_export/evaluation/sources.py",
                         "model_export/evaluation/clouds.py", "service/pipeline/*.py")  # fmt: skip


# Pipeline modules that only turn a feature into probabilities: no capture, cloud or feature
# depends on them, so a cache of those outlives a change to them.
_CLASSIFIER_ONLY = ("service/pipeline/classifier.py", "service/pipeline/ensemble.py",
                    "service/pipeline/novelty.py")  # fmt: skip


def code_digest(seed: bytes, patterns: tuple[str, ...]) -> str:
    """12 hex digits that change with `seed` or any file the glob patterns name (but those of
    `_CLASSIFIER_ONLY`)."""
    digest = hashlib.sha256(seed)
    skipped = {_PACKAGES / p for p in _CLASSIFIER_ONLY}
    for pattern in patterns:
        for path in sorted(_PACKAGES.glob(pattern)):
            if path not in skipped:
                digest.update(path.read_bytes())
    return digest.hexdigest()[:12]


def cache_tag(prep: Preprocessing) -> str:
    """A folder name that changes with the preprocessing or any code that makes a capture."""
    return code_digest(json.dumps(prep.to_dict(), sort_keys=True).encode(), _SOURCES_OF_A_CAPTURE)


def _path(cache: Path, case: Case) -> Path:
    return cache / f"{case.key}.npz"


def _work(args: tuple) -> tuple[str, str | None]:
    case, prep, cache, foreign_root = args
    try:
        entry = make_entry(case, prep, foreign_root)
    except ClientError as exc:
        return case.key, str(exc)
    path = _path(cache, case)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.stem}.tmp-{os.getpid()}.npz")
    np.savez_compressed(tmp, **entry)
    tmp.replace(path)
    return case.key, None


@dataclass(frozen=True)
class Entry:
    case: Case
    cloud: np.ndarray  # (M, 3) float32, metres, gravity-aligned gripper frame
    views: np.ndarray  # (V, 64, 64) float16 relative depth crops
    camera: str


def build(
    all_cases: list[Case],
    prep: Preprocessing,
    cache: Path,
    workers: int = 2,
    foreign_root: Path | None = None,
) -> list[Entry]:
    """Make every case not yet cached under cache/<cache_tag>, then load them all (cases that
    cannot be fused are left out with a warning naming them)."""
    cache = cache / cache_tag(prep)
    todo = [(c, prep, cache, foreign_root) for c in all_cases if not _path(cache, c).exists()]
    failed: dict[str, str] = {}
    with tqdm(total=len(todo), desc="benchmark captures", unit="capture", mininterval=2.0) as bar:
        results: Iterator[tuple[str, str | None]]
        if workers <= 1 or len(todo) <= 1:
            results = map(_work, todo)
        else:
            pool = multiprocessing.get_context("spawn").Pool(workers)
            results = pool.imap_unordered(_work, todo, chunksize=1)
        for key, error in results:
            if error:
                failed[key] = error
            bar.update(1)
        if workers > 1 and len(todo) > 1:
            pool.close()
            pool.join()
    if failed:
        warnings.warn(f"{len(failed)} captures could not be fused and are left out: "
                      + "; ".join(f"{k}: {v}" for k, v in sorted(failed.items())[:5]),
                      stacklevel=2)  # fmt: skip
    entries = []
    for c in all_cases:
        if c.key in failed:
            continue
        with np.load(_path(cache, c)) as npz:
            entries.append(Entry(c, npz["points_gravity_m"].astype(np.float32),
                                 npz["view_depth_m"], str(npz["camera"])))  # fmt: skip
    return entries
