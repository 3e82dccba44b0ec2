"""Replicas of the paper's two garment datasets (Stria & Hlavac, IROS 2018, Sec. IV).

    python -m model_export.datasets.replicas --out data/replicas \
        [--datasets random_grasp,lowest_point,unfolding_point] [--workers 2] [--limit N]

- ``random_grasp`` (after Kampouris et al. 2016): 3 pants x 59 grasp points, 3 shirts x 74,
  3 shorts x 20, 4 T-shirts x 56, 3 towels x 25 = 758 configurations of 16 items, 90 views.
- ``lowest_point`` (after Doumanoglou et al. 2014): 6 items each of pants, shirts, shorts and
  T-shirts; 20 regrasp sequences per item and lowest point, with 1 lowest point for pants and
  shirts and 2 for shorts and T-shirts = 720 sequences, 40 views.
- ``unfolding_point``: the same 24 items held by a shoulder or a waist corner, 15 sequences per
  item = 360 sequences, 40 views.

The solver regrasps whichever vertex hangs lowest, so "2 lowest points" is modelled as two
families of 20 seeds (``lowest_point`` 0 and 1); which leg or sleeve ends up lowest follows from
the random first grasp, it is not forced. Only the settled meshes are stored (see
`model_export.datasets.store`); captures are re-rendered from mesh and ``rig_seed``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path

from model_export.datasets.store import (
    ReplicaConfig,
    chunk_tasks,
    run_tasks,
    shard_path,
    stored_stats,
)
from model_export.garments.hanging import GARMENT_CLASSES

DATASETS = ("random_grasp", "lowest_point", "unfolding_point")
MANIFEST_NAME = "manifest.jsonl"


@dataclass(frozen=True)
class DatasetSpec:
    """How many items of each class a dataset holds and how each item is hung and seen.

    ``families`` lists, per class, the number of configurations of every family of an item
    (``lowest_point`` label = family index); config seeds are ``config_seed_base`` +
    ``family_seed_stride`` x family + sequence number, so they never collide within an item.
    """

    name: str
    item_prefix: str
    grasp_mode: str
    n_views: int
    item_seed_base: int
    items_per_class: tuple[tuple[str, int], ...]
    families: tuple[tuple[str, tuple[int, ...]], ...]
    config_seed_base: int = 0
    family_seed_stride: int = 100
    labelled_families: bool = False


_LP_ITEMS = (("pants", 6), ("shorts", 6), ("shirt", 6), ("tshirt", 6))
SPECS = {
    "random_grasp": DatasetSpec(
        name="random_grasp",
        item_prefix="rg",
        grasp_mode="random",
        n_views=90,
        item_seed_base=10_000,
        items_per_class=(("pants", 3), ("shorts", 3), ("shirt", 3), ("tshirt", 4), ("towel", 3)),
        families=(
            ("pants", (59,)),
            ("shorts", (20,)),
            ("shirt", (74,)),
            ("tshirt", (56,)),
            ("towel", (25,)),
        ),  # fmt: skip
    ),
    "lowest_point": DatasetSpec(
        name="lowest_point",
        item_prefix="lp",
        grasp_mode="lowest",
        n_views=40,
        item_seed_base=20_000,
        items_per_class=_LP_ITEMS,
        families=(("pants", (20,)), ("shorts", (20, 20)), ("shirt", (20,)), ("tshirt", (20, 20))),
        labelled_families=True,
    ),
    # The unfolding sequences of [8] show the same physical items as its lowest-point ones.
    "unfolding_point": DatasetSpec(
        name="unfolding_point",
        item_prefix="lp",
        grasp_mode="unfolding",
        n_views=40,
        item_seed_base=20_000,
        items_per_class=_LP_ITEMS,
        families=(("pants", (15,)), ("shorts", (15,)), ("shirt", (15,)), ("tshirt", (15,))),
        config_seed_base=500,
    ),
}


def replica_configs(dataset: str) -> list[ReplicaConfig]:
    """Every configuration of one dataset, in class, item, family, sequence order."""
    if dataset not in SPECS:
        raise ValueError(f"unknown dataset {dataset!r}; expected one of {DATASETS}")
    spec = SPECS[dataset]
    families = dict(spec.families)
    configs: list[ReplicaConfig] = []
    for class_name, n_items in spec.items_per_class:
        for i in range(n_items):
            item_seed = spec.item_seed_base + 100 * GARMENT_CLASSES.index(class_name) + i
            item_config = 0
            for family, n_sequences in enumerate(families[class_name]):
                for seq in range(n_sequences):
                    config_seed = spec.config_seed_base + spec.family_seed_stride * family + seq
                    configs.append(
                        ReplicaConfig(
                            dataset=dataset,
                            index=len(configs),
                            item_id=f"{spec.item_prefix}-{class_name}-{i}",
                            item_config=item_config,
                            class_name=class_name,
                            grasp_mode=spec.grasp_mode,
                            item_seed=item_seed,
                            config_seed=config_seed,
                            n_views=spec.n_views,
                            rig_seed=item_seed * 1000 + config_seed,
                            lowest_point=family if spec.labelled_families else None,
                        )
                    )
                    item_config += 1
    return configs


def write_manifest(configs: list[ReplicaConfig], path: Path) -> None:
    """One JSON line per configuration: its fields plus the shard (relative path) holding it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    with tmp.open("w") as f:
        for c in configs:
            f.write(json.dumps({**asdict(c), "shard": str(shard_path(Path("."), c))}) + "\n")
    tmp.replace(path)


def read_manifest(path: Path) -> list[ReplicaConfig]:
    """The configurations a manifest lists, in file order."""
    configs = []
    with path.open() as f:
        for line in f:
            raw = json.loads(line)
            raw.pop("shard", None)
            configs.append(ReplicaConfig(**raw))
    return configs


@dataclass(frozen=True)
class SynthesisRun:
    """What one call of `synthesise` did: configurations hung now, found stored, and the time."""

    computed: int
    already_stored: int
    seconds: float
    workers: int


def synthesise(
    root: Path, datasets: tuple[str, ...] = DATASETS, workers: int = 2, limit: int | None = None
) -> SynthesisRun:
    """Hang every (or the first ``limit`` of each dataset's) configuration not yet stored.

    Writes ``root/manifest.jsonl`` (all datasets, unlimited) and one shard per chunk of an
    item's configurations as soon as the chunk is done, so an interrupted run resumes.
    """
    write_manifest([c for d in DATASETS for c in replica_configs(d)], root / MANIFEST_NAME)
    wanted = [c for d in datasets for c in replica_configs(d)[:limit]]
    tasks = chunk_tasks(root, wanted)
    missing = sum(len(t) for t in tasks)
    started = time.perf_counter()
    computed = run_tasks(root, tasks, workers)
    seconds = time.perf_counter() - started
    return SynthesisRun(computed, len(wanted) - missing, seconds, workers)


def dataset_report(root: Path, datasets: tuple[str, ...], run: SynthesisRun) -> dict:
    """Per dataset: stored configurations and items per class, views, settled fraction."""
    report: dict = {}
    for d in datasets:
        configs = replica_configs(d)
        stats = stored_stats(root, configs)
        stored = [c for c in configs if c.index in stats]
        items = {(c.class_name, c.item_id) for c in stored}
        settled = sum(stats[c.index] for c in stored)
        report[d] = {
            "configurations_per_class": dict(Counter(c.class_name for c in stored)),
            "items_per_class": dict(Counter(class_name for class_name, _ in items)),
            "views_per_configuration": SPECS[d].n_views,
            "complete": len(stored) == len(configs),
            "settled_fraction": round(settled / max(1, len(stored)), 3),
        }
    minutes = run.seconds / 60.0
    report["configs_per_min"] = round(run.computed / minutes, 2) if run.computed else None
    report["seconds"] = round(run.seconds, 1)
    report["workers"] = run.workers
    report["configurations_computed"] = run.computed
    return report


def main(argv: list[str] | None = None) -> SynthesisRun:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("data/replicas"))
    ap.add_argument("--datasets", default=",".join(DATASETS), help="comma-separated")
    ap.add_argument("--workers", type=int, default=2, help="processes, one per core")
    ap.add_argument("--limit", type=int, default=None, help="first N configurations per dataset")
    ap.add_argument("--report", type=Path, default=Path("reports/datasets.json"))
    args = ap.parse_args(argv)
    datasets = tuple(d.strip() for d in args.datasets.split(",") if d.strip())
    unknown = set(datasets) - set(DATASETS)
    if unknown:
        ap.error(f"unknown datasets {sorted(unknown)}; expected some of {DATASETS}")
    # One process per core: the solver and the renderer must not spawn threads of their own.
    for var in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    run = synthesise(args.out, datasets, args.workers, args.limit)
    report = dataset_report(args.out, datasets, run)
    args.report.parent.mkdir(parents=True, exist_ok=True)
    args.report.write_text(json.dumps(report, indent=2) + "\n")
    print(
        f"{run.computed} configurations hung, {run.already_stored} already stored, "
        f"{run.seconds:.0f} s on {run.workers} workers -> {args.out}, {args.report}"
    )
    return run


if __name__ == "__main__":
    main()
