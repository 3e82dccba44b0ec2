"""Storage of the replica datasets: settled meshes in sharded ``.npz`` files, re-rendered on demand.

Layout under the store root::

    manifest.jsonl                          one line per configuration (datasets.replicas)
    items/{class}-{item_seed}.npz           faces (F, 3) int32, once per item
    shards/{dataset}/{item_id}-{chunk}.npz  up to CHUNK_SIZE configurations of one item:
        item_config (C,) int32, vertices_gripper_m (C, V, 3) float16 (metres, gripper frame),
        settled (C,) bool, n_frames (C,) int32, mean_stretch (C,) float32, grasp_vertex (C,) int32

A shard is written (atomically) as soon as its chunk is hung, so a run resumes where it stopped.
"""

from __future__ import annotations

import multiprocessing
import os
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from model_export.garments.hanging import HungGarment, hang_garment, make_item
from model_export.sensor.render import frame_and_render
from service.pipeline.capture import Capture

CHUNK_SIZE = 10
DEFAULT_ROOT = Path("data/replicas")


@dataclass(frozen=True)
class ReplicaConfig:
    """One configuration of a replica dataset, traceable to its seeds.

    ``index`` numbers the configurations of ``dataset``; ``item_config`` those of the item.
    ``lowest_point`` is the lowest-point family (0 or 1) of a lowest-point sequence, else None.
    ``rig_seed`` seeds the camera rig, the arm jitter and the sensor noise of its capture.
    """

    dataset: str
    index: int
    item_id: str
    item_config: int
    class_name: str
    grasp_mode: str
    item_seed: int
    config_seed: int
    n_views: int
    rig_seed: int
    width: int = 640
    height: int = 480
    lowest_point: int | None = None


def shard_path(root: Path, config: ReplicaConfig) -> Path:
    """The shard file that holds ``config``'s mesh."""
    chunk = config.item_config // CHUNK_SIZE
    return root / "shards" / config.dataset / f"{config.item_id}-{chunk:02d}.npz"


def faces_path(root: Path, config: ReplicaConfig) -> Path:
    return root / "items" / f"{config.class_name}-{config.item_seed}.npz"


def hang_config(config: ReplicaConfig) -> HungGarment:
    """Make the item and hang it as the configuration says (deterministic in its seeds)."""
    item = make_item(config.class_name, config.item_seed)
    return hang_garment(item, config.grasp_mode, config.config_seed)


def stored_vertices(hung: HungGarment) -> np.ndarray:
    """(V, 3) float16, metres, gripper frame: the mesh exactly as a shard keeps it."""
    return hung.vertices_gripper_m.astype(np.float16)


def _savez_atomic(path: Path, **arrays: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.stem}.tmp-{os.getpid()}.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(path)


def _stored_item_configs(path: Path) -> set[int]:
    if not path.exists():
        return set()
    with np.load(path) as shard:
        return {int(k) for k in shard["item_config"]}


def synthesise_chunk(root: Path, configs: list[ReplicaConfig]) -> int:
    """Hang the configurations of one shard that it lacks, rewrite it; returns how many were hung.

    All ``configs`` must belong to the same shard.
    """
    path = shard_path(root, configs[0])
    if any(shard_path(root, c) != path for c in configs):
        raise ValueError("synthesise_chunk takes the configurations of one shard only")
    records: dict[int, dict[str, Any]] = {}
    if path.exists():
        with np.load(path) as shard:
            for j, k in enumerate(shard["item_config"]):
                records[int(k)] = {name: shard[name][j] for name in shard.files}
    computed = 0
    for c in configs:
        if c.item_config in records:
            continue
        hung = hang_config(c)
        if not faces_path(root, c).exists():
            _savez_atomic(faces_path(root, c), faces=hung.faces.astype(np.int32))
        records[c.item_config] = {
            "item_config": np.int32(c.item_config),
            "vertices_gripper_m": stored_vertices(hung),
            "settled": np.bool_(hung.settled),
            "n_frames": np.int32(hung.n_frames),
            "mean_stretch": np.float32(hung.mean_stretch),
            "grasp_vertex": np.int32(hung.grasp_vertex),
        }
        computed += 1
    keys = sorted(records)
    names = records[keys[0]].keys()
    _savez_atomic(path, **{n: np.stack([records[k][n] for k in keys]) for n in names})
    return computed


def chunk_tasks(root: Path, configs: list[ReplicaConfig]) -> list[list[ReplicaConfig]]:
    """The configurations not yet stored, grouped by shard (one task per shard)."""
    by_shard: dict[Path, list[ReplicaConfig]] = defaultdict(list)
    for c in configs:
        by_shard[shard_path(root, c)].append(c)
    tasks = []
    for path, group in by_shard.items():
        stored = _stored_item_configs(path)
        missing = [c for c in group if c.item_config not in stored]
        if missing:
            tasks.append(missing)
    return tasks


def _run_task(args: tuple[str, list[ReplicaConfig]]) -> tuple[int, int]:
    root, configs = args
    return len(configs), synthesise_chunk(Path(root), configs)


def run_tasks(root: Path, tasks: list[list[ReplicaConfig]], workers: int) -> int:
    """Run the tasks, in this process (workers <= 1) or in a spawned pool; returns hung count."""
    total = sum(len(t) for t in tasks)
    computed = 0
    with tqdm(total=total, desc="replicas", unit="config", mininterval=2.0) as bar:
        if workers <= 1 or len(tasks) <= 1:
            for task in tasks:
                n = synthesise_chunk(root, task)
                computed += n
                bar.update(len(task))
            return computed
        # Big meshes first, so that no long task is left alone at the end.
        order = sorted(tasks, key=lambda t: -len(t) * (t[0].class_name in ("pants", "shirt")))
        with multiprocessing.get_context("spawn").Pool(workers) as pool:
            jobs = [(str(root), t) for t in order]
            for size, n in pool.imap_unordered(_run_task, jobs, chunksize=1):
                computed += n
                bar.update(size)
    return computed


def stored_stats(root: Path, configs: list[ReplicaConfig]) -> dict[int, bool]:
    """``index`` -> settled, for every configuration of ``configs`` found in the store."""
    by_shard: dict[Path, list[ReplicaConfig]] = defaultdict(list)
    for c in configs:
        by_shard[shard_path(root, c)].append(c)
    out: dict[int, bool] = {}
    for path, group in by_shard.items():
        if not path.exists():
            continue
        with np.load(path) as shard:
            settled = dict(zip(shard["item_config"].tolist(), shard["settled"].tolist(),
                               strict=True))  # fmt: skip
        out.update({c.index: bool(settled[c.item_config]) for c in group
                    if c.item_config in settled})  # fmt: skip
    return out


def load_mesh(config: ReplicaConfig, root: Path = DEFAULT_ROOT) -> tuple[np.ndarray, np.ndarray]:
    """The stored settled mesh of ``config``.

    Returns
    -------
    vertices_gripper_m : (V, 3) float32, metres, gripper frame (pin at the origin, z up), with
        the float16 rounding of the store (about 1 mm at 1.5 m).
    faces : (F, 3) int32.
    """
    path = shard_path(root, config)
    with np.load(path) as shard:
        hits = np.flatnonzero(shard["item_config"] == config.item_config)
        if hits.size == 0:
            raise KeyError(f"{config.dataset}/{config.index} is not stored in {path}")
        vertices = shard["vertices_gripper_m"][hits[0]].astype(np.float32)
    with np.load(faces_path(root, config)) as item:
        faces = item["faces"]
    return vertices, faces


def render_config(config: ReplicaConfig, root: Path = DEFAULT_ROOT) -> Capture:
    """Re-render the capture of a stored configuration (deterministic in ``rig_seed``).

    Returns
    -------
    Capture of ``config.n_views`` depth frames (width x height, float32 metres, 0 = missing)
    with T_world_camera and T_world_gripper, framed by `model_export.datasets.garment_set`'s rule.
    """
    vertices, faces = load_mesh(config, root)
    rng = np.random.default_rng(config.rig_seed)
    return frame_and_render(vertices, faces, config.n_views, config.width, config.height, rng)
