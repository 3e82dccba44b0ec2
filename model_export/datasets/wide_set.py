"""The wide training set: domain-randomised garments of every family, fused, stored compactly.

    python -m model_export.datasets.wide_set --out data/wide_set --target 10000 --minutes 60

Configuration `i` is drawn from its index alone (ranges stated once, here):

- class: the five in turn; an item is two configurations (`item_seed` 3,000,000 + i // 2, far
  from every benchmark seed);
- family (per item): sewn flat patterns with the wide ranges (`garments.patterns.WIDE`, wide
  fabrics) 70 %, 3-D rest shapes (`garments.rest_shapes`) 30 %;
- solver (sewn only): XPBD 75 %, mass-spring 25 %;
- grasp: XPBD sewn garments random / lowest / unfolding point, the others random / lowest;
  30 % of the configurations stop after 60-200 frames (partially settled);
- rig: the product's 60 %, the second profile (`sensor.profiles`) 40 %; 36 views on the
  product's rig.

From configuration 10,000 on (`DRAW2_START`, the second draw) the family is half sewn, half
3-D rest shapes, and the rest shapes take the `garments.rest_shapes.Style` choices too (arms
below the horizontal, a wider stance, raised collars, the cloth's resolution). Everything else
is drawn as before, so configurations below 10,000 are what they always were.

From configuration 18,300 on (`DRAW3_START`, the third draw) the families are drawn as in the
second, and half of the captures keep only the frames of a partial turn: the longest prefix
whose wrist angles cover at most a drawn 150-330° (`turn_prefix`; at least 6 frames), as a
robot that stops turning early sends them. The other half turn the whole circle. The partial
turn is drawn from a stream of its own, so nothing else about a configuration moves.

From configuration 20,300 on (`DRAW4_START`, the fourth draw) every item is of the third design
family, silhouettes sketched in front view and inflated (`garments.sketched`), hung by XPBD
from a random point or its lowest; everything else (frames, rig, partial turns) is drawn as in
the third draw.

Each configuration is fused by the service's pipeline; 2,048 points of the cloud are kept,
quantised to 16 bits in the cloud's bounding box, in shards of `--shard` configurations
(resumable: a shard on disk is never made again). Everything else regenerates from the index.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from model_export.datasets.captures import hang_config, render_with
from model_export.datasets.garment_set import GarmentConfig
from model_export.garments.hanging import GARMENT_CLASSES
from service.errors import ClientError
from service.pipeline.capture import Capture
from service.pipeline.flow import Preprocessing, fuse_capture
from service.pipeline.session import turn_coverage_deg

ITEM_SEED_BASE = 3_000_000
DRAW2_START = 10_000
DRAW3_START = 18_300
DRAW4_START = 20_300
PARTIAL_TURN_SHARE = 0.5
PARTIAL_TURN_DEG = (150.0, 330.0)
MIN_PREFIX_FRAMES = 6
N_POINTS = 2048
FIELDS = ("label", "item", "family", "solver", "rig", "camera", "grasp")


def draw_of(i: int) -> int:
    """Which draw configuration i belongs to: 1 below `DRAW2_START`, 2 from it on, 3 from
    `DRAW3_START` on, 4 from `DRAW4_START` on."""
    return 1 if i < DRAW2_START else 2 if i < DRAW3_START else 3 if i < DRAW4_START else 4


def config_of(i: int) -> dict[str, Any]:
    """The drawn configuration of index i (deterministic)."""
    item_seed = ITEM_SEED_BASE + i // 2
    cls = GARMENT_CLASSES[(i // 2) % len(GARMENT_CLASSES)]
    per_item = np.random.default_rng([item_seed, 0x5E7])
    draw = draw_of(i)
    family = "sewn" if per_item.random() < (0.7 if draw == 1 else 0.5) else "rest_shape"
    family = "sketched" if draw == 4 else family
    rng = np.random.default_rng([i, 0x5E8])
    solver = "xpbd" if family != "sewn" or rng.random() < 0.75 else "mass_spring"
    sewn_xpbd = family == "sewn" and solver == "xpbd"
    grasps = ("random", "lowest", "unfolding") if sewn_xpbd else ("random", "lowest")
    grasp = grasps[int(rng.integers(len(grasps)))]
    max_frames = int(rng.integers(60, 201)) if rng.random() < 0.3 else None
    rig = "product" if rng.random() < 0.6 else "second"
    turn_deg = None
    if draw >= 3:
        turns = np.random.default_rng([i, 0x5EB])
        if turns.random() < PARTIAL_TURN_SHARE:
            turn_deg = float(turns.uniform(*PARTIAL_TURN_DEG))
    return {"index": i, "label": cls, "item_seed": item_seed, "family": family, "draw": draw,
            "solver": solver, "grasp": grasp, "max_frames": max_frames, "rig": rig,
            "turn_deg": turn_deg}  # fmt: skip


def turn_prefix(capture: Capture, max_deg: float) -> Capture:
    """The capture's longest prefix of frames whose wrist angles cover at most `max_deg` of the
    circle (`service.pipeline.session.turn_coverage_deg`, as a session counts its turn), and
    never fewer than `MIN_PREFIX_FRAMES`."""
    n = len(capture.depth)
    keep = min(n, MIN_PREFIX_FRAMES)
    while keep < n and turn_coverage_deg(capture.T_world_gripper[: keep + 1]) <= max_deg:
        keep += 1
    return Capture(
        depth=capture.depth[:keep],
        intrinsics=capture.intrinsics,
        T_world_camera=capture.T_world_camera[:keep],
        T_world_gripper=capture.T_world_gripper[:keep],
    )


def quantise(points_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(P, 3) metres -> (P, 3) uint16 in the points' bounding box, and the box (2, 3) float32."""
    lo, hi = points_m.min(0).astype(np.float32), points_m.max(0).astype(np.float32)
    span = np.maximum(hi.astype(np.float64) - lo, 1e-9)
    q = np.rint((points_m - lo) / span * 65535).clip(0, 65535).astype(np.uint16)
    return q, np.stack([lo, hi])


def dequantise(q: np.ndarray, bbox_m: np.ndarray) -> np.ndarray:
    """The inverse of `quantise`, to within half a step of 1/65535 of the box: float32 metres."""
    lo, hi = bbox_m.astype(np.float64)
    return (lo + q.astype(np.float64) / 65535.0 * (hi - lo)).astype(np.float32)


def make_row(i: int) -> dict[str, Any]:
    """Hang, render and fuse configuration i; its quantised 2,048 points and tags."""
    c = config_of(i)
    g = GarmentConfig(c["label"], c["item_seed"], c["grasp"], config_seed=i % 2)
    shapes = min(c["draw"], 2)  # the third draw's garments are the second's; only its turns differ
    v, faces = hang_config(g, c["solver"], c["family"], wide=True, max_frames=c["max_frames"],
                           draw=shapes)  # fmt: skip
    capture, camera = render_with(c["rig"], v, faces, 36, np.random.default_rng([i, 0x5E9]))
    if c["turn_deg"] is not None:
        capture = turn_prefix(capture, c["turn_deg"])
    row = {**c, "camera": camera, "item": f"wide-{c['label']}-{c['item_seed']}"}
    try:
        points = fuse_capture(capture, Preprocessing())
    except ClientError:
        return {**row, "n_fused": 0, "q": np.zeros((N_POINTS, 3), np.uint16),
                "bbox": np.zeros((2, 3), np.float32)}  # fmt: skip
    pick = np.random.default_rng([i, 0x5EA]).choice(len(points), N_POINTS,
                                                     replace=len(points) < N_POINTS)  # fmt: skip
    q, bbox = quantise(points[np.sort(pick)].astype(np.float64))
    return {**row, "n_fused": len(points), "q": q, "bbox": bbox}


def _write_shard(path: Path, rows: list[dict[str, Any]]) -> None:
    arrays: dict[str, Any] = {
        "index": np.array([r["index"] for r in rows], np.int64),
        "points_q": np.stack([r["q"] for r in rows]),
        "bbox_m": np.stack([r["bbox"] for r in rows]),
        "n_fused": np.array([r["n_fused"] for r in rows], np.int64),
        **{f: np.array([str(r[f]) for r in rows]) for f in FIELDS},
    }
    tmp = path.with_name(f"{path.stem}.tmp-{os.getpid()}.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(path)


def synthesise(
    out: Path, target: int, shard: int, minutes: float, workers: int, first: int = 0
) -> int:
    """Make the missing shards of configurations [first, target) until `minutes` run out
    (`first` a multiple of `shard`: the shards before it are left as they are, made or not)."""
    if first % shard:
        raise ValueError(f"--first {first} is not a multiple of --shard {shard}")
    out.mkdir(parents=True, exist_ok=True)
    todo = [k for k in range(first // shard, -(-target // shard))
            if not (out / f"shard-{k:05d}.npz").exists()]  # fmt: skip
    deadline = time.monotonic() + 60.0 * minutes
    made = 0
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(workers) as pool, tqdm(total=len(todo) * shard, unit="config") as bar:
        for k in todo:
            if time.monotonic() > deadline:
                break
            indices = range(k * shard, min((k + 1) * shard, target))
            rows = []
            for row in pool.imap(make_row, indices, chunksize=1):
                rows.append(row)
                bar.update(1)
            _write_shard(out / f"shard-{k:05d}.npz", rows)
            made += len(rows)
    return made


def load_shard(path: Path) -> tuple[list[np.ndarray], dict[str, np.ndarray]]:
    """The fused clouds ((2048, 3) float32 metres, gravity frame) of one shard and their tags."""
    with np.load(path) as npz:
        keep = np.flatnonzero(npz["n_fused"] > 0)
        # Each array read from the archive once: `npz[name]` decompresses the whole array on
        # every access, and indexing it per cloud read a shard's points once per cloud.
        points_q, bbox_m = npz["points_q"], npz["bbox_m"]
        clouds = [dequantise(points_q[j], bbox_m[j]) for j in keep]
        tags = {f: npz[f][keep] for f in ("index", *FIELDS)}
    return clouds, tags


def shard_paths(root: Path) -> list[Path]:
    return sorted(root.glob("shard-*.npz"))


def load_wide_set(
    root: Path, limit: int | None = None
) -> tuple[list[np.ndarray], dict[str, np.ndarray]]:
    """Every stored cloud ((2048, 3) float32 metres, gravity frame) and its tags, fused ones
    (the first `limit` only, when given)."""
    clouds: list[np.ndarray] = []
    parts: list[dict[str, np.ndarray]] = []
    for path in shard_paths(root):
        if limit is not None and len(clouds) >= limit:
            break
        more, tags = load_shard(path)
        clouds += more
        parts.append(tags)
    fields = ("index", *FIELDS)
    if not parts:
        return [], {f: np.array([]) for f in fields}
    tags = {f: np.concatenate([p[f] for p in parts]) for f in fields}
    if limit is not None:
        clouds, tags = clouds[:limit], {f: v[:limit] for f, v in tags.items()}
    return clouds, tags


def family_of(tags: dict[str, np.ndarray]) -> np.ndarray:
    """(n,) each capture's design family with its solver, e.g. "sewn/xpbd"."""
    return np.char.add(np.char.add(tags["family"].astype(str), "/"), tags["solver"].astype(str))


def family_groups(tags: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Held-out groups of the wide set, as boolean masks: each design family with its solver,
    and each rig."""
    family = family_of(tags)
    groups = {f"family {f}": family == f for f in np.unique(family)}
    groups |= {f"rig {r}": tags["rig"] == r for r in np.unique(tags["rig"])}
    return groups


def main() -> None:
    for var in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("data/wide_set"))
    ap.add_argument("--target", type=int, default=10_000)
    ap.add_argument("--shard", type=int, default=100)
    ap.add_argument("--minutes", type=float, default=60.0, help="stop making shards after this")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--first", type=int, default=0,
                    help="make only the shards from this configuration on (e.g. 18300, "
                    "DRAW3_START: the third draw alone)")  # fmt: skip
    a = ap.parse_args()
    started = time.perf_counter()
    made = synthesise(a.out, a.target, a.shard, a.minutes, a.workers, a.first)
    minutes = (time.perf_counter() - started) / 60.0
    have = len(list(a.out.glob("shard-*.npz"))) * a.shard
    print(f"made {made} configurations in {minutes:.1f} min ({made / max(minutes, 1e-9):.0f}/min); "
          f"about {min(have, a.target)} of {a.target} stored in {a.out}")  # fmt: skip


if __name__ == "__main__":
    main()
