"""More hand-made descriptors beside the default bundle's, chosen the way the others were.

    python -m model_export.evaluation.descriptor_variants [--shards N] [--workers 2]

The default bundle's classifier reads the encoder's feature, `size` (extent in metres, radius
per height band) and pooled FPFH. On an unseen design family its errors are mostly shorts taken
for T-shirts and shirts for T-shirts or pants (reports/descriptor_variants.md gives the
confusions). Three descriptors aimed at what tells those apart, each computed on the same
`descriptor_points` (2,048 seeded points) as the served ones:

- **slice topology**: the cloud cut into 8 equal height bands; in each, the points linked
  within 3 cm and within 5 cm, and per band and radius the number of linked parts holding at
  least 5 % of the band's points, the largest part's share and the second's (two legs, or a
  torso and its sleeves, are separate parts; a towel is one);
- **height profile**: 10 equal height bands; per band the share of the points, the 90th
  percentile distance from the vertical axis over the garment's height, and the ratio of the
  band's two horizontal spreads (a flat towel's is small, a tube's near 1);
- **surface area**: the log of the number of points the fusion extracted, which grows with the
  area of cloth the turn saw (a T-shirt has about half as much again as shorts of its size).

Each is appended to the shipped features, the shipped seed ensemble (`make_model("mlp5")`)
fitted with each wide-set group held out in turn, as `mlp_variants` and `ensemble_variants` did.
Two rules, fixed before the run: a descriptor is added only under `model_variants.adopt`'s (at
least `MIN_GAIN` above the shipped features' mean held-out accuracy, no group more than
`MAX_GROUP_LOSS` below); the height profile, about a millisecond a capture, replaces FPFH (about
ten) only if the mean is at most `CHEAPER_MAX_LOSS` below and no group `MAX_GROUP_LOSS` below.
The foreign meshes reach nothing here. Writes reports/descriptor_variants.{json,md}.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from joblib import Parallel, delayed
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from tqdm import tqdm

from model_export.bundles.wide import (
    columns,
    fit_model,
    make_model,
    per_shard,
    study_features,
    study_parser,
    write_study,
)
from model_export.datasets.wide_set import shard_paths
from model_export.evaluation.model_variants import (
    MAX_GROUP_LOSS,
    rule_text,
    score_variants,
    study_intro,
    study_report,
    variant_rows,
)
from service.pipeline.descriptors import descriptor_points

SHIPPED = "encoder + size + FPFH, MLP seed ensemble (shipped)"
CHEAPER = "encoder + size + height profile (no FPFH)"
CHEAPER_MAX_LOSS = 0.005
TOPOLOGY_BANDS = 8
TOPOLOGY_RADII_M = (0.03, 0.05)
TOPOLOGY_MIN_SHARE = 0.05
PROFILE_BANDS = 10
CACHE = Path("data/cache/descriptor_variants")


def _height_edges(z: np.ndarray, bands: int) -> np.ndarray:
    """Band edges from the 99th to the 1st height percentile, top first."""
    lo, hi = np.percentile(z, [1.0, 99.0])
    return np.linspace(hi, lo, bands + 1)


def slice_topology(points_m: np.ndarray) -> np.ndarray:
    """(TOPOLOGY_BANDS * len(TOPOLOGY_RADII_M) * 3,) float32: per radius and height band, the
    parts (points linked within the radius) holding at least TOPOLOGY_MIN_SHARE of the band's
    points, the largest part's share and the second's; zeros for a band of under 10 points."""
    p = np.asarray(points_m, dtype=np.float64)
    edges = _height_edges(p[:, 2], TOPOLOGY_BANDS)
    out: list[float] = []
    for radius in TOPOLOGY_RADII_M:
        for top, bottom in zip(edges[:-1], edges[1:], strict=True):
            band = p[(p[:, 2] <= top) & (p[:, 2] >= bottom)]
            if len(band) < 10:
                out += [0.0, 0.0, 0.0]
                continue
            pairs = cKDTree(band).query_pairs(radius, output_type="ndarray")
            n = len(band)
            graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
            _, part = connected_components(graph, directed=False)
            share = np.sort(np.bincount(part))[::-1] / n
            second = float(share[1]) if len(share) > 1 else 0.0
            out += [float((share >= TOPOLOGY_MIN_SHARE).sum()), float(share[0]), second]
    return np.array(out, dtype=np.float32)


def height_profile(points_m: np.ndarray) -> np.ndarray:
    """(3 * PROFILE_BANDS,) float32: per height band the share of the points, the 90th
    percentile distance from the vertical axis through the horizontal median over the height,
    and the ratio of the band's smaller horizontal standard deviation to its larger."""
    p = np.asarray(points_m, dtype=np.float64)
    z = p[:, 2]
    edges = _height_edges(z, PROFILE_BANDS)
    height = max(float(edges[0] - edges[-1]), 1e-3)
    xy = p[:, :2] - np.median(p[:, :2], axis=0)
    radius = np.linalg.norm(xy, axis=1)
    share, reach, flatness = [], [], []
    for top, bottom in zip(edges[:-1], edges[1:], strict=True):
        inside = (z <= top) & (z >= bottom)
        share.append(float(inside.mean()))
        if inside.sum() > 5:
            reach.append(float(np.percentile(radius[inside], 90.0)) / height)
            spread = np.sqrt(np.maximum(np.linalg.eigvalsh(np.cov(xy[inside].T)), 0.0))
            flatness.append(float(spread[0] / max(spread[1], 1e-6)))
        else:
            reach.append(0.0)
            flatness.append(0.0)
    return np.array(share + reach + flatness, dtype=np.float32)


DESCRIBERS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "topology": slice_topology,
    "profile": height_profile,
}


def _describe(clouds: list[np.ndarray]) -> np.ndarray:
    """(n, topology + profile columns) of stored clouds, each on its descriptor points."""
    rows = []
    for cloud in clouds:
        subset = descriptor_points(cloud, 0)
        rows.append(np.concatenate([f(subset) for f in DESCRIBERS.values()]))
    return np.stack(rows)


def candidate_descriptors(root: Path, shards: int | None, workers: int) -> np.ndarray:
    """The topology and profile columns of every stored wide cloud (cached per shard under the
    digest of this module), in `load_shard`'s order."""
    digest = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:12]

    def compute(clouds: list[np.ndarray]) -> np.ndarray:
        chunks = [clouds[i : i + 100] for i in range(0, len(clouds), 100)]
        jobs = (delayed(_describe)(c) for c in tqdm(chunks, desc="descriptors"))
        return np.concatenate(Parallel(n_jobs=workers)(jobs))

    rows, _ = per_shard(root, CACHE / digest, shards, compute)
    return rows


def surface_area(root: Path, shards: int | None) -> np.ndarray:
    """(n, 1) float32: log of each stored cloud's fused point count, in `load_shard`'s order."""
    counts = []
    for path in shard_paths(root)[:shards]:
        with np.load(path) as npz:
            n = npz["n_fused"]
            counts.append(n[n > 0])
    return np.log(np.concatenate(counts).astype(np.float64)).astype(np.float32)[:, None]


def variant_columns(width: dict[str, int], base: int, encoder_size: int) -> dict[str, np.ndarray]:
    """Each variant's columns of the study matrix [shipped | topology | profile | area]; the
    shipped features' first `encoder_size` are the encoder's and `size`'s."""
    shipped = np.arange(base)
    at, span = base, {}
    for name in ("topology", "profile", "area"):
        span[name] = np.arange(at, at + width[name])
        at += width[name]
    return {
        SHIPPED: shipped,
        "+ slice topology": np.concatenate([shipped, span["topology"]]),
        "+ height profile": np.concatenate([shipped, span["profile"]]),
        "+ surface area": np.concatenate([shipped, span["area"]]),
        "+ surface area + height profile": np.concatenate([shipped, span["area"], span["profile"]]),
        CHEAPER: np.concatenate([np.arange(encoder_size), span["profile"]]),
    }


def _held_out(name: str, x: np.ndarray, labels: np.ndarray, held: np.ndarray,
              picks: dict[str, np.ndarray]) -> tuple[float, list[list[int]]]:  # fmt: skip
    """Held-out accuracy of the shipped ensemble on the variant's columns, fitted on the rest,
    and its confusion matrix (rows: truth, columns: answer, classes in sorted order)."""
    cols = picks[name]
    model = fit_model(make_model("mlp5", 0.0), x[~held][:, cols], labels[~held])
    answer = model.predict(x[held][:, cols])
    classes = sorted(set(labels))
    truth = labels[held]
    confusion = [[int(((truth == a) & (answer == b)).sum()) for b in classes] for a in classes]
    return float((answer == truth).mean()), confusion


def cheaper_verdict(rows: list[dict[str, Any]]) -> bool:
    """Whether the FPFH-free variant is within `CHEAPER_MAX_LOSS` of the shipped mean and
    `MAX_GROUP_LOSS` of it on every group."""
    by = {r["variant"]: r for r in rows}
    shipped, cheap = by[SHIPPED], by[CHEAPER]
    worst = min(cheap["held_out"][g] - shipped["held_out"][g] for g in shipped["held_out"])
    return cheap["mean"] >= shipped["mean"] - CHEAPER_MAX_LOSS and worst >= -MAX_GROUP_LOSS


def confusion_lines(report: dict[str, Any]) -> list[str]:
    """The shipped features' confusions per held-out group, in markdown."""
    classes = report["classes"]
    lines = ["Confusions of the shipped features, each group held out (rows: truth):", ""]
    for group, matrix in report["confusions"][SHIPPED].items():
        lines += [f"**{group}**", "", "| truth \\ answer | " + " | ".join(classes) + " |",
                  "|---|" + "---|" * len(classes)]  # fmt: skip
        lines += [f"| {c} | " + " | ".join(str(v) for v in row) + " |"
                  for c, row in zip(classes, matrix, strict=True)]  # fmt: skip
        lines.append("")
    return lines


def markdown(report: dict[str, Any]) -> str:
    kept = "kept" if report["cheaper_adopted"] else "not adopted"
    lines = [
        *study_intro(report, "More descriptors beside the default bundle's", "descriptor_variants"),
        rule_text(report, "features"),
        "",
        f"Cheaper rule (fixed before the run): the height profile replaces FPFH only at most "
        f"{CHEAPER_MAX_LOSS:.3f} below the shipped mean and {MAX_GROUP_LOSS:.2f} below it on "
        f"every group: **{kept}**.",
        "",
        *confusion_lines(report),
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = study_parser(__doc__, Path("reports/descriptor_variants.json"))
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    started = time.perf_counter()
    features, _, prep, labels, groups = study_features(a)
    extra = candidate_descriptors(a.wide, a.shards, a.workers)
    area = surface_area(a.wide, a.shards)
    featured = time.perf_counter()
    shipped = features[:, columns(("size", "fpfh"))]
    x = np.concatenate([shipped, extra.astype(shipped.dtype), area.astype(shipped.dtype)], 1)
    topology = TOPOLOGY_BANDS * len(TOPOLOGY_RADII_M) * 3
    width = {"topology": topology, "profile": 3 * PROFILE_BANDS, "area": 1}
    picks = variant_columns(width, shipped.shape[1], len(columns(("size",))))
    scored = score_variants(partial(_held_out, picks=picks), list(picks), x, labels, groups,
                            a.workers)  # fmt: skip
    rows = variant_rows({k: s for k, (s, _) in scored.items()})
    confusions: dict[str, dict[str, list[list[int]]]] = {}
    for (name, group), (_, matrix) in scored.items():
        confusions.setdefault(name, {})[group] = matrix
    report = study_report(rows, shipped, labels, prep, SHIPPED, time.perf_counter() - featured,
                          featured - started, classes=sorted(set(labels)),
                          cheaper_adopted=cheaper_verdict(rows),
                          confusions=confusions)  # fmt: skip
    write_study(report, a.out, markdown(report))
    return report


if __name__ == "__main__":
    main()
