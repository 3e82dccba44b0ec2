"""Captures as a robot makes them: hand-eye errors, imperfect turns, and when to stop turning.

    python -m model_export.evaluation.capture_faults --workers 2

On the cross-design benchmark's captures (`evaluation.sources`: the same cases, hung and
rendered exactly as the benchmark does), the default bundle classifies:

- **hand-eye errors**: a constant camera-pose error of 0 / 0.5 / 1 / 2 cm and 0 / 1 / 2 / 4°
  (T_world_camera -> T_world_camera @ E, the same E for every view; direction and axis drawn
  per capture, the same at every size), the whole 4 x 4 grid, without and with pose refinement
  (`service.pipeline.refine`; on the diagonal also without its gain check);
- **imperfect turns**: a quarter of the frames dropped, a quarter duplicated, uneven wrist
  steps (36 angles drawn uniformly over the circle, re-rendered), a turn of 270° and of 180°
  (the first 27 and 18 views), and a garment that swings about the grasp point by up to 3°
  between views (re-rendered; the reported poses do not know it);
- **views so far**: the answer after the first 3, 6, ..., 36 views, as a session gives it.

For each, the accuracy and the fused cloud's distance to the hung mesh (the ground truth):
accuracy (mean fused point to mesh), completeness (mean mesh sample to cloud) and their mean,
the chamfer distance.

The stopping rule of the session route (`service.pipeline.session.StoppingRule`) is chosen
here, on the product's own designs only (`SELECTION_SOURCES`): the rule that uses the fewest
views on average while its accuracy at the stop stays within `RULE_TOLERANCE` of the accuracy
with every view. It is written into the default bundle's bundle.json; the foreign meshes are
only reported (a test checks that `choose_rule` refuses their rows).

Results are cached per capture (resumable), with the classifier's input of every condition
and view beside them: after a refit of the classifier alone, the rows are scored again from
them in seconds (`rescore`). The report is `reports/capture_faults.md`.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import time
from collections.abc import Callable, Iterable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from model_export.datasets.captures import render_with
from model_export.evaluation.sources import (
    FOREIGN_SOURCES,
    Case,
    Sizes,
    capture_rng,
    cases,
    code_digest,
    hang_case,
)
from model_export.sensor.render import framing_rig, render_capture
from model_export.sensor.rig import SensorRig
from service.bundle import Bundle, load_bundle
from service.errors import ClientError
from service.pipeline.capture import Capture
from service.pipeline.flow import cloud_feature, fuse_capture
from service.pipeline.refine import RefineReport, RefineSettings
from service.pipeline.session import StoppingRule, turn_coverage_deg
from service.settings import DEFAULT_BUNDLE

# Which sources are measured, and how: "full" (every condition) or "views" (views so far only).
STUDY_SOURCES = {"in_distribution": "full", "rest_shapes": "full", "second_rig": "views",
                 "foreign_meshes": "full", "foreign_meshes_second_rig": "views"}  # fmt: skip
SELECTION_SOURCES = ("in_distribution", "second_rig", "rest_shapes")
HAND_EYE = ((0.0, 0.0), (0.5, 1.0), (1.0, 2.0), (2.0, 4.0))
HAND_EYE_CM = (0.0, 0.5, 1.0, 2.0)
HAND_EYE_DEG = (0.0, 1.0, 2.0, 4.0)
# The rest of the 4 x 4 grid of shift and turn: plain and with the service's refinement.
HAND_EYE_GRID = tuple((cm, deg) for cm in HAND_EYE_CM for deg in HAND_EYE_DEG
                      if (cm, deg) not in HAND_EYE)  # fmt: skip
PREFIX_VIEWS = (3, 6, 9, 12, 15, 18, 21, 24, 27, 30, 33, 36)
DROP_SHARE = 0.25
DUPLICATE_SHARE = 0.25
SWING_DEG = 3.0
SWING_PERIOD_VIEWS = 9.0
PARTIAL_VIEWS = {"turn 270 deg": 27, "turn 180 deg": 18}
# Pose refinement as the service runs it (its last check: the views came closer by 0.2 %),
# and without that check, to measure what it buys.
REFINEMENTS = {
    "refined": RefineSettings(),
    "refined, no gain check": RefineSettings(min_gain=None, swing_min_gain=None),
}
RULE_TURNS_DEG = (30, 60, 90, 120, 150, 180, 210, 240, 270, 300, 330, 350)
RULE_TOPS = (0.0, 0.5, 0.6, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95)
RULE_TOLERANCE = 0.01
SOURCE_TOLERANCE = 0.02
SURFACE_SAMPLES = 20_000
CACHE = Path("data/cache/capture_faults")
REPORT = Path("reports/capture_faults")

_BUNDLE: Bundle | None = None


def _bundle() -> Bundle:
    global _BUNDLE
    if _BUNDLE is None:
        _BUNDLE = load_bundle(DEFAULT_BUNDLE, threads=1)
    return _BUNDLE


def hand_eye_error(cm: float, deg: float, rng: np.random.Generator) -> np.ndarray:
    """(4, 4) camera-frame error: a shift of `cm` and a turn of `deg` about a drawn axis."""
    axis, direction = rng.normal(size=3), rng.normal(size=3)
    E = np.eye(4)
    E[:3, :3] = Rotation.from_rotvec(np.radians(deg) * axis / np.linalg.norm(axis)).as_matrix()
    E[:3, 3] = direction / np.linalg.norm(direction) * cm / 100.0
    return E


def with_hand_eye_error(capture: Capture, case: Case, cm: float, deg: float) -> Capture:
    """The capture with a constant hand-eye error of `cm` and `deg` (T_world_camera @ E); its
    direction and axis drawn from the case's seed, the same at every size."""
    E = hand_eye_error(cm, deg, np.random.default_rng([case.seed, 0xE1]))
    return replace(capture, T_world_camera=capture.T_world_camera @ E)


def surface_samples(
    v: np.ndarray, faces: np.ndarray, n: int, rng: np.random.Generator
) -> np.ndarray:
    """(n, 3) points drawn uniformly by area on a triangle mesh."""
    tri = v[faces].astype(np.float64)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    pick = rng.choice(len(faces), n, p=area / area.sum())
    a, b = rng.random((2, n, 1))
    flip = (a + b) > 1
    a, b = np.where(flip, 1 - a, a), np.where(flip, 1 - b, b)
    t = tri[pick]
    return t[:, 0] + a * (t[:, 1] - t[:, 0]) + b * (t[:, 2] - t[:, 0])


def cloud_errors_mm(points: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Accuracy (cloud to mesh), completeness (mesh to cloud) and chamfer (their mean), mm."""
    acc = float(cKDTree(truth).query(points)[0].mean()) * 1000.0
    comp = float(cKDTree(points).query(truth)[0].mean()) * 1000.0
    return {"accuracy_mm": round(acc, 2), "completeness_mm": round(comp, 2),
            "chamfer_mm": round(0.5 * (acc + comp), 2)}  # fmt: skip


def _frames(cap: Capture, keep: Iterable[int] | np.ndarray) -> Capture:
    keep = list(keep)
    return Capture(cap.depth[keep], cap.intrinsics, cap.T_world_camera[keep],
                   cap.T_world_gripper[keep])  # fmt: skip


def _swing(n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 4, 4) the garment's pose in the gripper frame: a pendulum swing about the grasp
    point, about a drawn horizontal axis, of up to SWING_DEG."""
    phase, heading = rng.uniform(0, 2 * np.pi, 2)
    axis = np.array([np.cos(heading), np.sin(heading), 0.0])
    angles = np.radians(SWING_DEG) * np.sin(2 * np.pi * np.arange(n) / SWING_PERIOD_VIEWS + phase)
    motion = np.tile(np.eye(4), (n, 1, 1))
    motion[:, :3, :3] = Rotation.from_rotvec(angles[:, None] * axis).as_matrix()
    return motion


def nominal_capture(
    case: Case, foreign_root: Path | None = None
) -> tuple[np.ndarray, np.ndarray, Capture, SensorRig | None]:
    """The case hung and rendered as the benchmark does (`sources.make_capture`), with its
    mesh and, on the product's rig, the drawn rig (to render variants of the same turn)."""
    v, faces = hang_case(case, foreign_root)
    rng = capture_rng(case)
    if case.rig != "product":
        capture, _ = render_with(case.rig, v, faces, case.n_views, rng)
        return v, faces, capture, None
    # as `render_with` draws the product's rig (`sensor.render.frame_and_render`)
    rig = framing_rig(v, case.n_views, 640, 480, rng)
    return v, faces, render_capture(v, faces, rig, rng), rig


def classifier_digest() -> str:
    """The default bundle's classifier file, as its manifest names it."""
    manifest = json.loads((DEFAULT_BUNDLE / "bundle.json").read_text())
    return str(manifest["files"]["classifier.joblib"])


def score(bundle: Bundle, feature: np.ndarray) -> tuple[str, float]:
    """The bundle's label and top probability (4 digits) for one classifier input."""
    proba = bundle.classifier.probabilities(feature[None])[0]
    return bundle.classifier.classes[int(np.argmax(proba))], round(float(proba.max()), 4)


def run_case(
    case: Case, foreign_root: Path | None = None, only: Callable[[str], bool] | None = None
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Every condition of one capture: label, top probability, cloud errors, per condition
    (`only`: just the conditions it admits, and no views so far; after a change to pose
    refinement, or when conditions are added); and the classifier's input of each condition
    and view ("views k")."""
    bundle = _bundle()
    prep = bundle.preprocessing
    v, faces, capture, rig = nominal_capture(case, foreign_root)
    local = np.random.default_rng([case.seed, 0xFA17])
    mesh = surface_samples(v, faces, SURFACE_SAMPLES, local)
    out: dict[str, Any] = {"key": case.key, "source": case.source, "label": case.label,
                           "item": case.item, "classifier": classifier_digest(),
                           "conditions": {}, "views": []}  # fmt: skip
    features: dict[str, np.ndarray] = {}

    def answer(name: str, points: np.ndarray) -> tuple[str, float]:
        """The label and top probability of a fused cloud; its feature kept as `name`."""
        features[name] = cloud_feature(points, bundle.encoder, prep)
        return score(bundle, features[name])

    def evaluate(name: str, cap: Capture, refine: RefineSettings | None = None) -> None:
        if only is not None and not only(name):
            return
        report = RefineReport()
        t = time.perf_counter()
        try:
            points = fuse_capture(cap, prep, refine=refine, refine_report=report)
        except ClientError as exc:
            out["conditions"][name] = {"label": None, "error": exc.code}
            return
        fuse_ms = (time.perf_counter() - t) * 1000.0
        label, top = answer(name, points)
        truth = mesh @ cap.T_world_gripper[0, :3, :3].T  # the gravity-aligned gripper frame
        row = {"label": label, "top": top,
               "fuse_ms": round(fuse_ms, 1), **cloud_errors_mm(points, truth)}  # fmt: skip
        if refine is not None:
            row["refinement"] = report.to_dict()
        out["conditions"][name] = row

    evaluate("nominal", capture)
    for k in PREFIX_VIEWS:
        if k > capture.n_frames or only is not None:
            break
        part = _frames(capture, range(k))
        try:
            points = fuse_capture(part, prep)
        except ClientError:
            out["views"].append({"views": k, "label": None})
            continue
        label, top = answer(f"views {k}", points)
        out["views"].append({"views": k, "label": label, "top": top,
                             "turn_deg": round(turn_coverage_deg(part.T_world_gripper),
                                               3)})  # fmt: skip
    if STUDY_SOURCES[case.source] != "full":
        return out, features
    for cm, deg in HAND_EYE:
        bad = with_hand_eye_error(capture, case, cm, deg)
        name = f"hand-eye {cm:g} cm {deg:g} deg"
        if cm or deg:
            evaluate(name, bad)
        for suffix, settings in REFINEMENTS.items():
            evaluate(f"{name} {suffix}", bad, settings)
    for cm, deg in HAND_EYE_GRID:
        bad = with_hand_eye_error(capture, case, cm, deg)
        name = f"hand-eye {cm:g} cm {deg:g} deg"
        evaluate(name, bad)
        evaluate(f"{name} refined", bad, REFINEMENTS["refined"])
    n = capture.n_frames
    faults = np.random.default_rng([case.seed, 0xD0])
    evaluate("dropped 25%", _frames(capture, np.sort(faults.choice(n, n - int(n * DROP_SHARE),
                                                                   replace=False))))  # fmt: skip
    extra = faults.choice(n, int(n * DUPLICATE_SHARE), replace=False)
    evaluate("duplicated 25%", _frames(capture, np.sort(np.concatenate([np.arange(n), extra]))))
    for name, k in PARTIAL_VIEWS.items():
        evaluate(name, _frames(capture, range(min(k, n))))
    if rig is not None:
        angles = np.sort(faults.uniform(0.0, 2 * np.pi, rig.n_views))
        uneven = replace(rig, wrist_angles_rad=tuple(float(a) for a in angles))
        evaluate(
            "uneven wrist steps",
            render_capture(v, faces, uneven, np.random.default_rng([case.seed, 0xD1])),
        )
        swung = render_capture(v, faces, rig, np.random.default_rng([case.seed, 0xD2]),
                               garment_motion=_swing(rig.n_views, faults))  # fmt: skip
        evaluate("swinging 3 deg", swung)
        for suffix, settings in REFINEMENTS.items():
            evaluate(f"swinging 3 deg {suffix}", swung, settings)
    return out, features


def cache_tag() -> str:
    """Changes with the default bundle's encoder and preprocessing (not its classifier: rows
    are scored again from their features, `rescore`; nor bundle.json's stopping rule, which
    this study writes) and any code that makes or reads a capture."""
    manifest = json.loads((DEFAULT_BUNDLE / "bundle.json").read_text())
    files = {k: v for k, v in manifest["files"].items() if k != "classifier.joblib"}
    seed = json.dumps([files, manifest["preprocessing"]]).encode()
    patterns = ("model_export/garments/*.py", "model_export/sensor/*.py",
                "model_export/datasets/foreign.py", "model_export/datasets/captures.py",
                "model_export/evaluation/capture_faults.py", "service/pipeline/*.py")  # fmt: skip
    return code_digest(seed, patterns)


def _work(args: tuple[Case, Path, Path | None, Path | None]) -> str:
    case, folder, foreign_root, refresh_from = args
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if refresh_from is None or not (refresh_from / f"{case.key}.json").exists():
        row, features = run_case(case, foreign_root)
    else:  # the refined conditions and any new one, the rest as cached under another tag
        row = json.loads((refresh_from / f"{case.key}.json").read_text())
        features = read_features(refresh_from, case.key)
        if STUDY_SOURCES[case.source] == "full":
            kept = {k: v for k, v in row["conditions"].items() if "refined" not in k}

            def missing(name: str) -> bool:
                return name not in kept

            fresh, more = run_case(case, foreign_root, only=missing)
            row["conditions"] = kept | fresh["conditions"]
            features = {k: v for k, v in features.items() if "refined" not in k} | more
    path = folder / f"{case.key}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_features(folder, case.key, features)
    _write_row(path, row)
    return case.key


def _write_row(path: Path, row: dict[str, Any]) -> None:
    tmp = path.with_suffix(f".tmp-{os.getpid()}")
    tmp.write_text(json.dumps(row))
    tmp.replace(path)


def _features_path(folder: Path, key: str) -> Path:
    return folder / f"{key}.features.npz"


def write_features(folder: Path, key: str, features: dict[str, np.ndarray]) -> None:
    """A case's classifier inputs, one (D,) float32 array per condition or view, beside its
    row (written first: a row on disk always has its features)."""
    path = _features_path(folder, key)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}.npz")
    arrays: dict[str, Any] = dict(features)  # numpy's stub types every keyword as allow_pickle
    np.savez_compressed(tmp, **arrays)
    tmp.replace(path)


def read_features(folder: Path, key: str) -> dict[str, np.ndarray]:
    path = _features_path(folder, key)
    if not path.exists():
        return {}
    with np.load(path) as npz:
        return {k: npz[k] for k in npz.files}


def rescore(row: dict[str, Any], features: dict[str, np.ndarray], bundle: Bundle) -> dict[str, Any]:
    """The row as the bundle's classifier answers it, from the cached classifier inputs: labels
    and top probabilities change, the clouds' errors and the refinement reports do not."""

    def again(name: str, cell: dict[str, Any]) -> dict[str, Any]:
        if cell.get("label") is None:
            return cell
        if name not in features:
            raise RuntimeError(f"{row['key']}: no cached feature for {name!r}; rerun it")
        label, top = score(bundle, features[name])
        return {**cell, "label": label, "top": top}

    return {**row, "classifier": classifier_digest(),
            "conditions": {k: again(k, c) for k, c in row["conditions"].items()},
            "views": [again(f"views {s['views']}", s) for s in row["views"]]}  # fmt: skip


def study_cases(sizes: Sizes, foreign_root: Path | None = None) -> list[Case]:
    return [c for c in cases(sizes, foreign_root) if c.source in STUDY_SOURCES]


def collect(
    all_cases: list[Case],
    cache: Path,
    workers: int,
    foreign_root: Path | None = None,
    tag: str | None = None,
    refresh_from: str | None = None,
) -> list[dict[str, Any]]:
    """Run every case not yet cached under cache/<cache_tag>; every case's row. With
    `refresh_from` (a tag), only the refined conditions are run, the rest copied from it."""
    folder = cache / (tag or cache_tag())
    old = cache / refresh_from if refresh_from else None
    todo = [(c, folder, foreign_root, old) for c in all_cases
            if not (folder / f"{c.key}.json").exists()]  # fmt: skip
    with tqdm(total=len(todo), desc="capture faults", unit="capture", mininterval=2.0) as bar:
        if workers <= 1 or len(todo) <= 1:
            for item in todo:
                _work(item)
                bar.update(1)
        else:
            with multiprocessing.get_context("spawn").Pool(workers) as pool:
                for _ in pool.imap_unordered(_work, todo, chunksize=1):
                    bar.update(1)
    rows = [json.loads((folder / f"{c.key}.json").read_text()) for c in all_cases]
    current = classifier_digest()
    for i, row in enumerate(rows):
        # Rows without the field predate the cached features: they are read as they are.
        if row.get("classifier", current) != current:  # the classifier was refitted since
            rows[i] = rescore(row, read_features(folder, row["key"]), _bundle())
            _write_row(folder / f"{row['key']}.json", rows[i])
    return rows


def _stop(views: list[dict[str, Any]], rule: StoppingRule) -> dict[str, Any]:
    """Where a session following `rule` stops: its answer and the views it took (all of them,
    when the rule never settles)."""
    answered = [s for s in views if s.get("label") is not None]
    for s in answered:
        if rule.settled(s["turn_deg"], s["top"]):
            return s
    return (
        answered[-1] if answered else {"views": views[-1]["views"] if views else 0, "label": None}
    )


def rule_figures(rows: list[dict[str, Any]], rule: StoppingRule) -> dict[str, float]:
    """Accuracy at the stop, mean views used, and accuracy with every view."""
    stops = [(_stop(r["views"], rule), r["label"]) for r in rows]
    full = [(_stop(r["views"], StoppingRule(min_turn_deg=400.0)), r["label"]) for r in rows]
    return {"accuracy_at_stop": float(np.mean([s["label"] == y for s, y in stops])),
            "mean_views": float(np.mean([s["views"] for s, _ in stops])),
            "accuracy_all_views": float(np.mean([s["label"] == y for s, y in full])),
            "same_label_as_all_views": float(np.mean(
                [s["label"] == f["label"] for (s, _), (f, _) in zip(stops, full, strict=True)])),
            "captures": len(rows)}  # fmt: skip


def choose_rule(rows: list[dict[str, Any]]) -> tuple[StoppingRule, dict[str, float]]:
    """The rule with the fewest mean views whose accuracy at the stop is within RULE_TOLERANCE
    of every view's on the pooled captures and within SOURCE_TOLERANCE on each source, on the
    product's own designs (foreign rows are refused)."""
    sources = {r["source"] for r in rows}
    foreign = sources & set(FOREIGN_SOURCES)
    if foreign or not sources <= set(SELECTION_SOURCES):
        raise ValueError(f"the stopping rule is chosen on {SELECTION_SOURCES} only, not {foreign}")
    groups = [[r for r in rows if r["source"] == s] for s in sorted(sources)]
    best: tuple[float, StoppingRule, dict[str, float]] | None = None
    for turn in RULE_TURNS_DEG:
        for top in RULE_TOPS:
            rule = StoppingRule(float(turn), float(top))
            f = rule_figures(rows, rule)
            if f["accuracy_at_stop"] < f["accuracy_all_views"] - RULE_TOLERANCE:
                continue
            each = [rule_figures(g, rule) for g in groups]
            if any(
                e["accuracy_at_stop"] < e["accuracy_all_views"] - SOURCE_TOLERANCE for e in each
            ):
                continue
            if best is None or f["mean_views"] < best[0]:
                best = (f["mean_views"], rule, f)
    assert best is not None  # the 350 deg rule stops at the last view: always within tolerance
    chosen = replace(best[1], chosen_on=(
        f"fewest views with accuracy at the stop within {RULE_TOLERANCE:g} of all views' on "
        f"{', '.join(SELECTION_SOURCES)} pooled and within {SOURCE_TOLERANCE:g} on each "
        f"({len(rows)} captures of the product's own designs; "
        "model_export.evaluation.capture_faults)"))  # fmt: skip
    return chosen, best[2]


def _accuracy(rows: list[dict[str, Any]], condition: str) -> dict[str, float] | None:
    got = [(r["conditions"].get(condition), r["label"]) for r in rows]
    got = [(c, y) for c, y in got if c is not None]
    if not got:
        return None
    fused = [(c, y) for c, y in got if c.get("label") is not None]
    out = {"accuracy": float(np.mean([c.get("label") == y for c, y in got])), "captures": len(got)}
    for k in ("accuracy_mm", "chamfer_mm", "fuse_ms"):
        vals = [c[k] for c, _ in fused if k in c]
        if vals:
            out[k] = float(np.mean(vals))
    refined = [c["refinement"]["applied"] for c, _ in fused if "refinement" in c]
    if refined:
        out["refinement_applied"] = float(np.mean(refined))
    return out


PAIRED_RESAMPLES = 2000
PAIRED_CONDITIONS = tuple(f"hand-eye {cm:g} cm {deg:g} deg" for cm, deg in HAND_EYE[1:])


def paired_change(rows: list[dict[str, Any]], condition: str, reference: str = "nominal",
                  seed: int = 0) -> dict[str, Any] | None:  # fmt: skip
    """Accuracy at `condition` minus accuracy at `reference` on the captures that have both
    (each capture against itself): the captures lost (right at the reference, wrong at the
    condition) and gained, and a 90 % interval of the difference from resampling the garments
    with their captures (a garment's captures err alike, so they are drawn together)."""
    both = [r for r in rows if reference in r["conditions"] and condition in r["conditions"]]
    pairs = [(f"{r['source']}/{r['item']}", r["conditions"][reference].get("label") == r["label"],
              r["conditions"][condition].get("label") == r["label"]) for r in both]  # fmt: skip
    if not pairs:
        return None
    garments = sorted({g for g, _, _ in pairs})
    at = {g: i for i, g in enumerate(garments)}
    right = np.zeros((len(garments), 2))
    count = np.zeros(len(garments))
    for g, before, after in pairs:
        right[at[g]] += (before, after)
        count[at[g]] += 1
    rng = np.random.default_rng(seed)
    drawn = rng.integers(0, len(garments), (PAIRED_RESAMPLES, len(garments)))
    totals = right[drawn].sum(axis=1)
    differences = (totals[:, 1] - totals[:, 0]) / count[drawn].sum(axis=1)
    low, high = np.percentile(differences, [5.0, 95.0])
    before = np.array([b for _, b, _ in pairs])
    after = np.array([a for _, _, a in pairs])
    return {"difference": float(after.mean() - before.mean()),
            "lost": int((before & ~after).sum()), "gained": int((~before & after).sum()),
            "interval90": [float(low), float(high)], "captures": len(pairs),
            "garments": len(garments)}  # fmt: skip


def paired_losses(rows: list[dict[str, Any]], sources: list[str]) -> dict[str, Any]:
    """`paired_change` of every hand-eye error, refined (the service's gain check), against
    the nominal capture, per source and over the sources pooled."""
    groups = {s: [r for r in rows if r["source"] == s] for s in sources}
    groups["pooled"] = [r for r in rows if r["source"] in sources]
    return {g: {c: paired_change(rs, c + " refined") for c in PAIRED_CONDITIONS}
            for g, rs in groups.items()}  # fmt: skip


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    by_source: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        by_source.setdefault(r["source"], []).append(r)
    conditions = sorted({c for r in rows for c in r["conditions"]})
    summary: dict[str, Any] = {"sources": {}}
    for source, rs in by_source.items():
        curve = []
        for k in PREFIX_VIEWS:
            at = []
            for r in rs:
                step = next((s for s in r["views"] if s["views"] == k), None)
                if step is not None:
                    at.append((step, r["label"]))
            if at:
                right = float(np.mean([s["label"] == y for s, y in at]))
                curve.append({"views": k, "accuracy": right, "captures": len(at)})
        summary["sources"][source] = {
            "conditions": {c: a for c in conditions if (a := _accuracy(rs, c)) is not None},
            "views_curve": curve,
        }
    full = [s for s, v in summary["sources"].items() if PAIRED_CONDITIONS[0] in v["conditions"]]
    summary["paired"] = paired_losses(rows, full)
    own = [r for r in rows if r["source"] in SELECTION_SOURCES]
    rule, figures = choose_rule(own)
    summary["stopping_rule"] = {"rule": {"min_turn_deg": rule.min_turn_deg,
                                         "min_top_probability": rule.min_top_probability,
                                         "chosen_on": rule.chosen_on},
                                "selection": figures,
                                "per_source": {s: rule_figures(rs, rule)
                                               for s, rs in by_source.items()}}  # fmt: skip
    return summary


def write_rule(rule: dict[str, Any], bundle_dir: Path = DEFAULT_BUNDLE) -> None:
    """Put the chosen stopping rule into the bundle's bundle.json (no hashed file changes)."""
    path = bundle_dir / "bundle.json"
    manifest = json.loads(path.read_text())
    manifest["stopping_rule"] = rule
    path.write_text(json.dumps(manifest, indent=2) + "\n")


def paired_lines(paired: dict[str, Any] | None) -> list[str]:
    """The paired losses' table in markdown (none for a summary without them)."""
    if not paired:
        return []
    lines = ["### Accuracy lost to the error, each capture against itself without it", "",
             "Refined (the service's gain check) at the error, against the plain capture without "
             "it; points of accuracy, the 90 % interval from resampling the garments with their "
             "captures, and the captures lost and gained.", "",
             "| source | " + " | ".join(c.removeprefix("hand-eye ") for c in PAIRED_CONDITIONS)
             + " | captures (garments) |", "|---" * (len(PAIRED_CONDITIONS) + 2) + "|"]  # fmt: skip
    for group, by in paired.items():
        cells, size = [], ""
        for c in PAIRED_CONDITIONS:
            p = by.get(c)
            if p is None:
                cells.append("-")
                continue
            low, high = p["interval90"]
            cells.append(f"{100 * p['difference']:+.1f} ({100 * low:+.1f} to {100 * high:+.1f}; "
                         f"{p['lost']} lost, {p['gained']} gained)")  # fmt: skip
            size = f"{p['captures']} ({p['garments']})"
        lines.append(f"| {group} | " + " | ".join(cells) + f" | {size} |")
    return [*lines, ""]


def markdown(summary: dict[str, Any], seconds: float | None) -> str:
    rows_s = summary.get("rows_seconds")
    timing = (f"{seconds:.0f} s" if seconds is not None
              else "this report rewritten from the cached rows"
              + (f", computed in {rows_s:.0f} s" if rows_s else ""))  # fmt: skip
    lines = ["# Captures as a robot makes them", "",
             "**All data synthetic.** `foreign_meshes*` rest on the eight third-party meshes (test "
             "only, never fitted or chosen on); the other sources are the product's own designs "
             "(`model_export/evaluation/sources.py`). Default bundle, 2 CPU cores. Run: "
             f"`python -m model_export.evaluation.capture_faults --workers 2` ({timing}).",
             ""]  # fmt: skip
    full = [s for s, v in summary["sources"].items() if "hand-eye 0.5 cm 1 deg" in v["conditions"]]
    lines += [
        "## Hand-eye error: accuracy (fused cloud to mesh / chamfer, mm), without and with "
        "refinement",
        "",
    ]
    lines += ["| source | error | plain | refined (the service's: 0.2 % gain check) | F applied "
              "| refined, no gain check | F applied "
              "| refine + fuse ms (2 workers sharing the cores; alone: "
              "reports/refine_latency.json) |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip

    def cell(c: dict[str, Any]) -> str:
        return (
            f"{c['accuracy']:.3f} ({c.get('accuracy_mm', 0):.1f} / {c.get('chamfer_mm', 0):.1f} mm)"
        )

    for s in full:
        c = summary["sources"][s]["conditions"]
        for cm, deg in HAND_EYE:
            name = f"hand-eye {cm:g} cm {deg:g} deg"
            plain = c["nominal"] if not (cm or deg) else c[name]
            ref, unchecked = c[name + " refined"], c[name + " refined, no gain check"]
            lines.append(
                f"| {s} | {cm:g} cm, {deg:g}° | {cell(plain)} | {cell(ref)} "
                f"| {ref.get('refinement_applied', 0):.0%} | {cell(unchecked)} "
                f"| {unchecked.get('refinement_applied', 0):.0%} | {ref.get('fuse_ms', 0):.0f} |"
            )
    lines += [
        "",
        "Accuracy over the source's captures ("
        + ", ".join(
            f"{s}: {summary['sources'][s]['conditions']['nominal']['captures']}" for s in full
        )
        + ").",
        "",
    ]
    lines += paired_lines(summary.get("paired"))
    lines += ["### The whole grid: accuracy plain -> refined (chamfer, mm, refined)", "",
              "Rows: the shift; columns: the turn (the same drawn direction and axis at every "
              "size, per capture).", ""]  # fmt: skip
    for s in full:
        c = summary["sources"][s]["conditions"]
        lines += [f"**{s}**", "", "| shift \\ turn | " + " | ".join(f"{d:g}°" for d in HAND_EYE_DEG)
                  + " |", "|---" * (len(HAND_EYE_DEG) + 1) + "|"]  # fmt: skip
        for cm in HAND_EYE_CM:
            cells = []
            for deg in HAND_EYE_DEG:
                name = f"hand-eye {cm:g} cm {deg:g} deg"
                plain = c.get("nominal" if not (cm or deg) else name)
                ref = c.get(name + " refined")
                cells.append(
                    f"{plain['accuracy']:.2f} -> {ref['accuracy']:.2f} "
                    f"({ref.get('chamfer_mm', 0):.1f})"
                    if plain and ref
                    else "-"
                )
            lines.append(f"| {cm:g} cm | " + " | ".join(cells) + " |")
        lines.append("")
    lines += ["## Imperfect turns: accuracy (chamfer to the mesh, mm)", ""]
    names = ["nominal", "dropped 25%", "duplicated 25%", "uneven wrist steps", "turn 270 deg",
             "turn 180 deg", "swinging 3 deg", "swinging 3 deg refined",
             "swinging 3 deg refined, no gain check"]  # fmt: skip
    lines += ["| source | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    for s in full:
        c = summary["sources"][s]["conditions"]
        cells = [
            f"{c[n]['accuracy']:.3f} ({c[n].get('chamfer_mm', 0):.1f})" if n in c else "-"
            for n in names
        ]
        lines.append(f"| {s} | " + " | ".join(cells) + " |")
    r = summary["stopping_rule"]
    rule = r["rule"]
    lines += ["", "## Views so far, and when to stop turning", "",
              f"Chosen rule: settled once the views cover **{rule['min_turn_deg']:g}°** and the "
              f"top probability is at least **{rule['min_top_probability']:g}**; "
              f"{rule['chosen_on']}.", "",
              "| source | accuracy at the stop | mean views used | accuracy with all views "
              "| same label as with all views | captures |",
              "|---|---|---|---|---|---|"]  # fmt: skip
    for s, f in r["per_source"].items():
        lines.append(f"| {s} | {f['accuracy_at_stop']:.3f} | {f['mean_views']:.1f} | "
                     f"{f['accuracy_all_views']:.3f} | {f['same_label_as_all_views']:.3f} | "
                     f"{f['captures']} |")  # fmt: skip
    lines += ["", "Accuracy after the first k views (36 views a turn on the product's rig):", ""]
    ks = [p["views"] for p in next(iter(summary["sources"].values()))["views_curve"]]
    lines += ["| source | " + " | ".join(str(k) for k in ks) + " |", "|---" * (len(ks) + 1) + "|"]
    for s, v in summary["sources"].items():
        acc = {p["views"]: p["accuracy"] for p in v["views_curve"]}
        lines.append(
            f"| {s} | " + " | ".join(f"{acc[k]:.2f}" if k in acc else "-" for k in ks) + " |"
        )
    lines += ["", "![capture faults](figures/capture_faults.png)", ""]
    return "\n".join(lines)


def figure(summary: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    for s, v in summary["sources"].items():
        c = v["conditions"]
        if "hand-eye 0.5 cm 1 deg" in c:
            x = range(len(HAND_EYE))
            names = [f"hand-eye {cm:g} cm {deg:g} deg" if cm or deg else "nominal"
                     for cm, deg in HAND_EYE]  # fmt: skip
            plain = [c[n]["accuracy"] for n in names]
            ref = [c[f"hand-eye {cm:g} cm {deg:g} deg refined"]["accuracy"] for cm, deg in HAND_EYE]
            line = a.plot(x, plain, "o--", label=f"{s} plain")[0]
            a.plot(x, ref, "o-", color=line.get_color(), label=f"{s} refined")
        curve = v["views_curve"]
        b.plot([p["views"] for p in curve], [p["accuracy"] for p in curve], "o-", label=s)
    a.set_xticks(range(len(HAND_EYE)), [f"{cm:g} cm\n{deg:g}°" for cm, deg in HAND_EYE])
    a.set_ylabel("accuracy")
    a.set_title("constant hand-eye error")
    a.legend(fontsize=7)
    b.set_xlabel("views so far")
    b.set_ylabel("accuracy")
    b.set_title("answer while the wrist turns")
    b.legend(fontsize=7)
    fig.suptitle("Synthetic captures; foreign_meshes: third-party designs, test only", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cache", type=Path, default=CACHE)
    ap.add_argument("--report", type=Path, default=REPORT)
    ap.add_argument("--no-write-rule", action="store_true", help="leave bundle.json as it is")
    ap.add_argument(
        "--tag",
        default=None,
        help="read the cached rows of this tag (a report "
        "rewritten after a code change that does not touch the captures)",
    )
    ap.add_argument("--refresh-from", default=None, metavar="TAG",
                    help="after a change to pose refinement only (or new conditions): rerun "
                    "the refined conditions and any not in TAG, copy the rest from it")  # fmt: skip
    a = ap.parse_args()
    started = time.perf_counter()
    all_cases = study_cases(Sizes())
    folder = a.cache / (a.tag or cache_tag())
    computed = sum(not (folder / f"{c.key}.json").exists() for c in all_cases)
    rows = collect(all_cases, a.cache, a.workers, tag=a.tag, refresh_from=a.refresh_from)
    summary = summarise(rows)
    seconds: float | None = time.perf_counter() - started if computed else None
    summary["seconds"] = None if seconds is None else round(seconds, 1)
    summary["captures_computed"] = computed
    previous = a.report.with_suffix(".json")
    if seconds is None and previous.exists():
        # Rewritten from cached rows: say how long the run that computed them took.
        before = json.loads(previous.read_text())
        summary["rows_seconds"] = before.get("seconds") or before.get("rows_seconds")
    a.report.parent.mkdir(parents=True, exist_ok=True)
    a.report.with_suffix(".json").write_text(json.dumps(summary, indent=1) + "\n")
    figure(summary, a.report.parent / "figures" / "capture_faults.png")
    a.report.with_suffix(".md").write_text(markdown(summary, seconds))
    if not a.no_write_rule:
        write_rule(summary["stopping_rule"]["rule"])
    print(markdown(summary, seconds))


if __name__ == "__main__":
    main()
