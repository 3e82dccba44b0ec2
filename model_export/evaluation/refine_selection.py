"""How pose refinement's schedule was chosen: the smear it leaves, on the product's own designs.

    python -m model_export.evaluation.refine_selection --workers 2

Accuracy over 75 captures moves in steps of 1.3 points, too coarse to choose a fit's settings
by. The synthetic hand-eye error is known, so what refinement leaves of it can be measured
directly: every hung-mesh sample x is placed by each view i at P_i T_i^-1 x (P_i the refined
camera pose in the gripper frame, T_i the true one). The part of that displacement which
differs between views is the smear that blurs the fused cloud; the part common to all views
(a shift or turn of the whole cloud, what F cannot see) changes no shape. Reported: the smear
(RMS over samples and views, mm), the common offset (RMS, mm), the share of captures where
the correction was applied, and the fit's time (one thread).

Captures: every fifth case of each class of `in_distribution` and `rest_shapes` (three a class
and source, 30 in all), hung and rendered as the benchmark does, at the hand-eye errors of
`capture_faults.HAND_EYE` (the same drawn direction and axis). Only the product's own designs
are read: the foreign meshes are never used to choose (a test checks `selection_cases`).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from model_export.evaluation.capture_faults import (
    HAND_EYE,
    nominal_capture,
    study_cases,
    surface_samples,
    with_hand_eye_error,
)
from model_export.evaluation.sources import FOREIGN_SOURCES, Case, Sizes
from service.bundle import load_bundle
from service.pipeline.flow import segment_and_cut
from service.pipeline.fusion import gravity_frame_poses
from service.pipeline.refine import RefineReport, RefineSettings, refine_poses
from service.settings import DEFAULT_BUNDLE

SOURCES = ("in_distribution", "rest_shapes")
CLASSES = ("pants", "shorts", "shirt", "tshirt", "towel")
PER_CLASS = 3
STRIDE = 5
MESH_SAMPLES = 1500
REPORT = Path("reports/refine_selection")

_ALL_PAIRS = (float("inf"),) * 3
_TO_15_MM = (0.06,) * 3 + (0.04,) * 3 + (0.025,) * 3 + (0.015,) * 3
# The schedule was chosen with voxel thinning (the rows marked so), then the thinning, then
# how many views' points fit F.
_VOXEL = RefineSettings(thinning="voxel", normal_neighbours=10, fit_source_stride=1)
VARIANTS: dict[str, RefineSettings] = {
    "F: every pair from the start, reach to 15 mm (voxel thinning)": replace(
        _VOXEL, pair_reach_m=_ALL_PAIRS, max_distance_m=_TO_15_MM, swing=False, min_gain=None
    ),
    "F: pairs join as the reach narrows, to 15 mm (voxel thinning)": replace(
        _VOXEL, max_distance_m=_TO_15_MM, swing=False, min_gain=None
    ),
    "F: pairs join as the reach narrows, to 25 mm (voxel thinning)": replace(
        _VOXEL, swing=False, min_gain=None
    ),
    "F: the same, random draws on local planes": RefineSettings(
        swing=False, min_gain=None, fit_source_stride=1
    ),
    "service's with voxel thinning (+ gain check, + swing)": _VOXEL,
    "service's with random draws, F from every view's points": RefineSettings(fit_source_stride=1),
    "service's now: random draws, F from every 2nd view's points (chosen)": RefineSettings(),
}


def selection_cases(sizes: Sizes | None = None) -> list[Case]:
    """Every STRIDE-th case of each class of SOURCES, PER_CLASS of them (own designs only)."""
    every = [c for c in study_cases(sizes or Sizes()) if c.source in SOURCES]
    picked = []
    for source in SOURCES:
        for label in CLASSES:
            of = [c for c in every if c.source == source and c.label == label]
            picked += of[::STRIDE][:PER_CLASS]
    if any(c.source in FOREIGN_SOURCES for c in picked):
        raise ValueError("refinement is chosen on the product's own designs only")
    return picked


def smear_mm(P: np.ndarray, T_true: np.ndarray, x: np.ndarray) -> tuple[float, float]:
    """(smear, common offset), RMS in mm, of the samples x (K, 3) placed by the views at poses
    P (N, 4, 4) whose true poses are T_true (both camera in the gripper frame)."""
    M = P @ np.linalg.inv(T_true)
    d = np.einsum("vij,kj->vki", M[:, :3, :3], x) + M[:, None, :3, 3] - x[None]
    common = d.mean(0)
    smear = float(np.sqrt(((d - common) ** 2).sum(-1).mean()))
    return smear * 1000.0, float(np.sqrt((common**2).sum(-1).mean())) * 1000.0


def run_case(case: Case) -> dict[str, Any]:
    prep = load_bundle(DEFAULT_BUNDLE, threads=1).preprocessing
    v, faces, capture, _ = nominal_capture(case)
    samples = surface_samples(v, faces, MESH_SAMPLES, np.random.default_rng([case.seed, 0x5E]))
    samples = samples @ capture.T_world_gripper[0, :3, :3].T  # the gravity-aligned gripper frame
    T_true = gravity_frame_poses(capture.T_world_camera, capture.T_world_gripper)
    out: dict[str, Any] = {"key": case.key, "source": case.source, "levels": {}}
    for cm, deg in HAND_EYE:
        bad = with_hand_eye_error(capture, case, cm, deg)  # as capture_faults draws it
        crops, _ = segment_and_cut(bad, prep.region, prep.support)
        T_bad = gravity_frame_poses(bad.T_world_camera, bad.T_world_gripper)
        rows = {}
        for name, settings in VARIANTS.items():
            report = RefineReport()
            t = time.perf_counter()
            P = refine_poses(crops, bad.T_world_camera, T_bad, settings, report)
            ms = (time.perf_counter() - t) * 1000.0
            smear, common = smear_mm(P, T_true, samples)
            rows[name] = {"smear_mm": smear, "common_mm": common, "applied": report.applied,
                          "ms": ms}  # fmt: skip
        smear, common = smear_mm(T_bad, T_true, samples)
        rows["reported poses"] = {"smear_mm": smear, "common_mm": common}
        out["levels"][f"{cm:g} cm {deg:g} deg"] = rows
    return out


def _work(case: Case) -> dict[str, Any]:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    return run_case(case)


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for level in rows[0]["levels"]:
        out[level] = {}
        for name in ["reported poses", *VARIANTS]:
            got = [r["levels"][level][name] for r in rows]
            smear = np.array([g["smear_mm"] for g in got])
            out[level][name] = {
                "smear_mm": float(smear.mean()),
                "smear_p90_mm": float(np.percentile(smear, 90)),
                "common_mm": float(np.mean([g["common_mm"] for g in got])),
                **(
                    {
                        "applied": float(np.mean([g["applied"] for g in got])),
                        "ms": float(np.mean([g["ms"] for g in got])),
                    }
                    if name in VARIANTS
                    else {}
                ),  # fmt: skip
            }
    return out


def markdown(summary: dict[str, Any], n: int, seconds: float) -> str:
    lines = ["# Pose refinement: what it leaves of a hand-eye error", "",
             f"**Synthetic captures of the product's own designs only** ({n}: "
             f"{', '.join(SOURCES)}, {PER_CLASS} a class each; no foreign mesh is read). "
             "Run: `python -m model_export.evaluation.refine_selection --workers 2` "
             f"({seconds:.0f} s on the 2 cores). Smear: the part of each view's displacement of "
             "the hung mesh that differs between views (RMS, mm; mean, and 90th percentile "
             "over captures); common: the part shared by all views (a whole-cloud offset, "
             "which F cannot see and no class depends on); fit time on one thread.",
             ""]  # fmt: skip
    levels = list(summary)
    lines += ["| variant | " + " | ".join(levels) + " |", "|---" * (len(levels) + 1) + "|"]
    for name in summary[levels[0]]:
        cells = []
        for level in levels:
            f = summary[level][name]
            cell = f"{f['smear_mm']:.1f} (p90 {f['smear_p90_mm']:.1f}; common {f['common_mm']:.1f})"
            if "applied" in f:
                cell += f", applied {f['applied']:.0%}, {f['ms']:.0f} ms"
            cells.append(cell)
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--report", type=Path, default=REPORT)
    a = ap.parse_args()
    started = time.perf_counter()
    todo = selection_cases()
    rows = []
    with tqdm(total=len(todo), desc="refine selection", unit="capture") as bar:
        if a.workers <= 1:
            for case in todo:
                rows.append(_work(case))
                bar.update(1)
        else:
            with multiprocessing.get_context("spawn").Pool(a.workers) as pool:
                for row in pool.imap(_work, todo, chunksize=1):
                    rows.append(row)
                    bar.update(1)
    summary = summarise(rows)
    seconds = time.perf_counter() - started
    a.report.parent.mkdir(parents=True, exist_ok=True)
    a.report.with_suffix(".json").write_text(
        json.dumps(
            {
                "summary": summary,
                "captures": [r["key"] for r in rows],
                "seconds": round(seconds, 1),
            },
            indent=1,
        )
        + "\n"  # fmt: skip
    )
    text = markdown(summary, len(rows), seconds)
    a.report.with_suffix(".md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
