"""Does the wide set's third draw (half of it partial turns) belong in the default's fit?

    python -m model_export.evaluation.partial_turns

The wide set's first two draws turn the whole circle; from `DRAW3_START` on, half of the
captures keep only a partial turn of 150-330° (`datasets.wide_set.turn_prefix`), as a robot
that stops early, or a session answering before the turn is done, sends them. Here the
default's recipe (`bundles.wide.make_model` of the shipped model on the default bundle's own
features: int8 encoder over four turned draws, size and FPFH) is fitted twice for each wide-set
group held out (`family_groups`: a design family with its solver, or a rig):

- without the third draw (the first two draws: the training set the choices before it saw);
- with it.

Both are scored on the same held-out captures, split in two: the first two draws' (whole
turns) and the third draw's partial turns. The rule, fixed before the run (`adopt`): the third
draw joins the default's fit only if the mean over the held-out groups on whole turns falls by
at most `MAX_WHOLE_LOSS` and on partial turns rises by at least `MIN_PARTIAL_GAIN`. The
foreign meshes reach nothing here. Writes reports/partial_turns.{json,md}.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from joblib import Parallel, delayed
from tqdm import tqdm

from model_export.bundles.wide import (
    WITHOUT_C,
    columns,
    fit_model,
    make_model,
    study_features,
    study_parser,
    write_study,
)
from model_export.datasets import wide_set

MAX_WHOLE_LOSS = 0.005
MIN_PARTIAL_GAIN = 0.01
WITHOUT, WITH = "without the third draw", "with the third draw"


def _held_out(model: str, C: float, x: np.ndarray, labels: np.ndarray, train: np.ndarray,
              scored: dict[str, np.ndarray]) -> dict[str, float]:  # fmt: skip
    fitted = fit_model(make_model(model, C), x[train], labels[train])
    return {k: float((fitted.predict(x[m]) == labels[m]).mean()) if m.any() else float("nan")
            for k, m in scored.items()}  # fmt: skip


def _mean(values: list[float]) -> float:
    """The mean over the groups that hold such captures (a group without any scores NaN)."""
    kept = [v for v in values if not np.isnan(v)]
    return round(float(np.mean(kept)), 4) if kept else float("nan")


def adopt(means: dict[str, dict[str, float]]) -> bool:
    """The rule: whole turns lose at most `MAX_WHOLE_LOSS`, partial turns gain at least
    `MIN_PARTIAL_GAIN` (means over the held-out groups)."""
    whole = means[WITH]["whole turns"] - means[WITHOUT]["whole turns"]
    partial = means[WITH]["partial turns"] - means[WITHOUT]["partial turns"]
    return bool(whole >= -MAX_WHOLE_LOSS and partial >= MIN_PARTIAL_GAIN)


def markdown(report: dict[str, Any]) -> str:
    groups = list(report["held_out"][WITHOUT])
    lines = [
        "# The third draw: partial turns in the default's fit",
        "",
        "**Synthetic data only** (the wide training set). Run: `python -m "
        f"model_export.evaluation.partial_turns` ({report['seconds']:.0f} s on 2 cores). "
        f"Features: {report['features']}. Model: {report['model']}. Each group held out in "
        "turn; both fits scored on the same held-out captures: the first two draws' whole "
        "turns and the third draw's partial turns (150-330°).",
        "",
        f"Training captures: {report['training']}.",
        "",
        "| fit | held-out captures | mean | " + " | ".join(groups) + " |",
        "|---|---|---|" + "---|" * len(groups),
    ]
    for fit in (WITHOUT, WITH):
        for part in ("whole turns", "partial turns"):
            cells = " | ".join(f"{report['held_out'][fit][g][part]:.3f}" for g in groups)
            lines.append(f"| {fit} | {part} | {report['means'][fit][part]:.4f} | {cells} |")
    counts = " | ".join(
        f"{report['scored'][g]['whole turns']} / {report['scored'][g]['partial turns']}"
        for g in groups
    )
    lines += [
        f"| captures scored | whole / partial | | {counts} |",
        "",
        f"Rule (fixed before the run): the third draw joins the default's fit only if whole "
        f"turns lose at most {MAX_WHOLE_LOSS:.3f} and partial turns gain at least "
        f"{MIN_PARTIAL_GAIN:.2f} (means over the held-out groups). "
        f"**{'Adopted' if report['adopt'] else 'Not adopted'}.**",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = study_parser(__doc__, Path("reports/partial_turns.json"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--bundle", type=Path, default=Path("bundles/default"),
                    help="whose recipe (descriptors, model, C) is fitted")  # fmt: skip
    a = ap.parse_args(argv)
    started = time.perf_counter()
    recipe = json.loads((a.bundle / "bundle.json").read_text())["provenance"]["classifier"][
        "recipe"
    ]
    features, tags, prep, labels, groups = study_features(a)
    index = tags["index"].astype(int)
    third = index >= wide_set.DRAW3_START
    partial = np.array([wide_set.config_of(int(i))["turn_deg"] is not None for i in index])
    x = features[:, columns(tuple(recipe["descriptors"]))]
    jobs, keys = [], []
    for name, g in groups.items():
        scored = {"whole turns": g & ~third, "partial turns": g & third & partial}
        for fit, train in ((WITHOUT, ~g & ~third), (WITH, ~g)):
            jobs.append(delayed(_held_out)(recipe["model"], float(recipe["C"]), x, labels, train,
                                           scored))  # fmt: skip
            keys.append((fit, name))
    done = Parallel(n_jobs=a.workers)(tqdm(jobs, desc="fit x group"))
    held: dict[str, dict[str, dict[str, float]]] = {WITHOUT: {}, WITH: {}}
    for (fit, name), acc in zip(keys, done, strict=True):
        held[fit][name] = {k: round(v, 4) for k, v in acc.items()}
    means = {fit: {part: _mean([v[part] for v in held[fit].values()])
                   for part in ("whole turns", "partial turns")} for fit in held}  # fmt: skip
    for fit in held:
        print(f"  {fit:24s} whole {means[fit]['whole turns']:.4f} "
              f"partial {means[fit]['partial turns']:.4f}", flush=True)  # fmt: skip
    report = {
        "selection": "leave one wide-set group out, mean accuracy (as bundles.wide)",
        "features": f"encoder (int8, {prep.test_time_samples} turned draws) + "
        f"{' + '.join(recipe['descriptors'])}, {x.shape[1]} columns, {len(labels)} captures",
        "model": recipe["model"] if recipe["model"] in WITHOUT_C else
        f"{recipe['model']} C={recipe['C']:g}",
        "training": f"{int((~third).sum())} captures of the first two draws, "
        f"{int(third.sum())} of the third ({int((third & partial).sum())} partial turns)",
        "scored": {name: {"whole turns": int((g & ~third).sum()),
                          "partial turns": int((g & third & partial).sum())}
                   for name, g in groups.items()},
        "held_out": held,
        "means": means,
        "rule": {"max_whole_loss": MAX_WHOLE_LOSS, "min_partial_gain": MIN_PARTIAL_GAIN},
        "adopt": adopt(means),
        "seconds": round(time.perf_counter() - started, 1),
    }  # fmt: skip
    write_study(report, a.out, markdown(report))
    print(markdown(report))
    return report


if __name__ == "__main__":
    main()
