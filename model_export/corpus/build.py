"""Build the pretraining shape corpus: procedural families plus grouped real meshes.

Run ``python -m model_export.corpus.build --seed 0 --per-family 200 --out data/corpus/corpus.npz``
to regenerate the cache and ``reports/corpus.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from model_export.corpus.base_meshes import BASE_MESH_GROUPS, load_base_meshes
from model_export.corpus.families import CLOTH_LIKE_FAMILIES, PROCEDURAL_FAMILIES
from model_export.corpus.meshes import rotation, transformed
from model_export.corpus.sampling import sample_surface
from service.pipeline.sampling import normalise_unit_ball

N_POINTS = 2048
VAL_FRACTION = 0.1
_REPO_ROOT = Path(__file__).resolve().parents[2]
BASE_MESHES_CANDIDATES = (
    _REPO_ROOT / "data" / "base-meshes-2048.npz",
    _REPO_ROOT / "shared" / "data" / "base-meshes-2048.npz",
    _REPO_ROOT.parent / "shared" / "data" / "base-meshes-2048.npz",
)
CLASS_NAMES: tuple[str, ...] = (*PROCEDURAL_FAMILIES, *BASE_MESH_GROUPS)
# The widened corpus (``--cloth-like``): the same classes, then the cloth-like families, so that a
# network pretrained on the first can go on with the second (its head widened by rows).
WIDENED_CLASS_NAMES: tuple[str, ...] = (*CLASS_NAMES, *CLOTH_LIKE_FAMILIES)


@dataclass(frozen=True)
class ShapeCorpus:
    """Point clouds with class labels and a train/validation split.

    Attributes
    ----------
    points : (S, 2048, 3) float32, unitless, each cloud zero mean inside the unit ball, z up
    labels : (S,) int64, index into ``class_names``
    class_names : the procedural families, then the real-mesh groups
    is_val : (S,) bool, True for the ~10 % validation shapes (stratified per class)
    """

    points: NDArray[np.float32]
    labels: NDArray[np.int64]
    class_names: tuple[str, ...]
    is_val: NDArray[np.bool_]

    def counts(self) -> dict[str, int]:
        """Number of shapes per class name."""
        per_class = np.bincount(self.labels, minlength=len(self.class_names))
        return {name: int(n) for name, n in zip(self.class_names, per_class, strict=True)}


def locate_base_meshes() -> Path:
    """The first existing file of :data:`BASE_MESHES_CANDIDATES`; raises if there is none."""
    for path in BASE_MESHES_CANDIDATES:
        if path.is_file():
            return path
    tried = ", ".join(str(p) for p in BASE_MESHES_CANDIDATES)
    raise FileNotFoundError(f"base-meshes-2048.npz not found; tried {tried}")


def sample_family_shape(family: str, seed: int, index: int) -> NDArray[np.float32]:
    """Draw shape ``index`` of a procedural family and sample it.

    The shape depends only on (seed, family position, index), so corpora of different sizes
    share their first shapes. A random yaw is applied, since nothing should hinge on it.

    Returns
    -------
    (2048, 3) float32, unitless, zero mean, inside the unit ball, z up.
    """
    family_index = WIDENED_CLASS_NAMES.index(family)
    rng = np.random.default_rng([seed, family_index, index])
    mesh = {**PROCEDURAL_FAMILIES, **CLOTH_LIKE_FAMILIES}[family](rng)
    mesh = transformed(mesh, rotation_matrix=rotation("z", rng.uniform(0, 2 * np.pi)))
    return normalise_unit_ball(sample_surface(mesh, N_POINTS, rng))


def stratified_split(
    labels: NDArray[np.int64], rng: np.random.Generator, val_fraction: float = VAL_FRACTION
) -> NDArray[np.bool_]:
    """(S,) bool validation mask holding round(val_fraction * n) shapes of every class (>= 1)."""
    is_val = np.zeros(len(labels), dtype=bool)
    for label in np.unique(labels):
        members = np.flatnonzero(labels == label)
        n_val = max(1, round(val_fraction * len(members))) if len(members) > 1 else 0
        is_val[rng.permutation(members)[:n_val]] = True
    return is_val


def build_corpus(
    seed: int = 0,
    shapes_per_family: int = 200,
    base_meshes_path: Path | None = None,
    *,
    progress: bool = False,
    cloth_like: bool = False,
) -> ShapeCorpus:
    """Generate the corpus; the same arguments give identical arrays.

    Parameters
    ----------
    seed : int
        Seeds every procedural shape and the split.
    shapes_per_family : int
        Shapes drawn per procedural family; the real-mesh groups keep all their meshes.
    base_meshes_path : Path, optional
        ``base-meshes-2048.npz``; by default the first of :data:`BASE_MESHES_CANDIDATES`.
    progress : bool
        Show a tqdm bar over the procedural shapes.
    cloth_like : bool
        Add the cloth-like families as classes after all the others. The other shapes and their
        train/validation split stay exactly those of the corpus without them.
    """
    base = load_base_meshes(base_meshes_path or locate_base_meshes())
    jobs = [(f, i) for f in PROCEDURAL_FAMILIES for i in range(shapes_per_family)]
    points = np.empty((len(jobs) + len(base.points), N_POINTS, 3), dtype=np.float32)
    for k, (family, index) in enumerate(tqdm(jobs, disable=not progress, unit="shape")):
        points[k] = sample_family_shape(family, seed, index)
    for k, cloud in enumerate(base.points, start=len(jobs)):
        points[k] = normalise_unit_ball(cloud)
    names = [f for f, _ in jobs] + base.groups.tolist()
    labels = np.array([CLASS_NAMES.index(n) for n in names], dtype=np.int64)
    is_val = stratified_split(labels, np.random.default_rng([seed, len(CLASS_NAMES)]))
    if not cloth_like:
        return ShapeCorpus(points, labels, CLASS_NAMES, is_val)
    extra = [(f, i) for f in CLOTH_LIKE_FAMILIES for i in range(shapes_per_family)]
    more = np.empty((len(extra), N_POINTS, 3), dtype=np.float32)
    for k, (family, index) in enumerate(tqdm(extra, disable=not progress, unit="shape")):
        more[k] = sample_family_shape(family, seed, index)
    more_labels = np.array([WIDENED_CLASS_NAMES.index(f) for f, _ in extra], dtype=np.int64)
    more_val = stratified_split(more_labels, np.random.default_rng([seed, len(CLASS_NAMES), 1]))
    return ShapeCorpus(
        np.concatenate([points, more]),
        np.concatenate([labels, more_labels]),
        WIDENED_CLASS_NAMES,
        np.concatenate([is_val, more_val]),
    )


def save_corpus(corpus: ShapeCorpus, path: Path) -> None:
    """Write the corpus to an ``.npz`` cache; points are stored as float16 to halve its size."""
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        path,
        points=corpus.points.astype(np.float16),
        labels=corpus.labels,
        class_names=np.array(corpus.class_names),
        is_val=corpus.is_val,
    )


def load_corpus(path: Path) -> ShapeCorpus:
    """Read a cache written by :func:`save_corpus` (points back as float32)."""
    with np.load(path, allow_pickle=False) as data:
        return ShapeCorpus(
            data["points"].astype(np.float32),
            data["labels"].astype(np.int64),
            tuple(data["class_names"].tolist()),
            data["is_val"].astype(bool),
        )


def summarise(corpus: ShapeCorpus, seconds: float, seed: int, per_family: int) -> dict:
    """The JSON-ready summary written to ``reports/corpus.json``."""
    cloth = [f for f in CLOTH_LIKE_FAMILIES if f in corpus.class_names]
    return {
        "seed": seed,
        "shapes_per_family": per_family,
        "points_per_shape": N_POINTS,
        "n_procedural_families": len(PROCEDURAL_FAMILIES),
        **({"cloth_like_families": cloth} if cloth else {}),
        "n_base_mesh_groups": len(BASE_MESH_GROUPS),
        "n_classes": len(corpus.class_names),
        "procedural_families": list(PROCEDURAL_FAMILIES),
        "base_mesh_groups": list(BASE_MESH_GROUPS),
        "counts": corpus.counts(),
        "n_train": int((~corpus.is_val).sum()),
        "n_val": int(corpus.is_val.sum()),
        "seconds": round(seconds, 1),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--per-family", type=int, default=200)
    parser.add_argument("--out", type=Path, default=Path("data/corpus/corpus.npz"))
    parser.add_argument("--base-meshes", type=Path, default=None)
    parser.add_argument("--summary", type=Path, default=Path("reports/corpus.json"))
    parser.add_argument(
        "--cloth-like",
        action="store_true",
        help="add the cloth-like families (thin sheets and shells) as classes after the others",
    )
    args = parser.parse_args(argv)
    start = time.perf_counter()
    corpus = build_corpus(args.seed, args.per_family, args.base_meshes, progress=True,
                          cloth_like=args.cloth_like)  # fmt: skip
    seconds = time.perf_counter() - start
    save_corpus(corpus, args.out)
    summary = summarise(corpus, seconds, args.seed, args.per_family)
    args.summary.parent.mkdir(parents=True, exist_ok=True)
    args.summary.write_text(json.dumps(summary, indent=2) + "\n")
    for name, n in summary["counts"].items():
        print(f"{name:30s} {n:5d}")
    print(
        f"{len(corpus.labels)} shapes in {len(corpus.class_names)} classes "
        f"({summary['n_train']} train, {summary['n_val']} val) in {seconds:.1f} s -> {args.out}"
    )


if __name__ == "__main__":
    main()
