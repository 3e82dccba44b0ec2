"""What the third design family (inflated sketches) gains on the design families held out.

    python -m model_export.evaluation.sketched_family [--shards N]

reports/family_diversity.md found that, at a fixed size, a second family of the kinds the wide
set already has gains nothing over the better one alone: the lever left is a family of a new
kind. `garments.sketched` is one (outlines sketched in front view and inflated; the wide set's
fourth draw). This study asks whether it helps on families it is not, before any bundle is
fitted with it. For each of the older design families (with its solver) held out in turn, the
default recipe (the seed ensemble of five MLPs on encoder + size + FPFH) is fitted on:

- **without**: every capture of the other older families;
- **with**: those and every sketched capture;
- **swapped**: as *with*, less as many random captures of the other older families as there
  are sketched ones (the size of *without*: what the family is worth at a fixed size);

and scored on the family held out (accuracy, and per class). A last row holds the sketched
family out and fits on every older family: how new it is to the recipe.

Rule, fixed before the run: the sketched family joins the default bundle's training set when
*with* beats *without* by at least 0.005 on the mean over the older families held out, and by
no less than -0.01 on any of them. The foreign meshes reach nothing here.
Writes reports/sketched_family.{json,md}.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from joblib import Parallel, delayed
from sklearn.base import BaseEstimator

from model_export.bundles.wide import (
    columns,
    fit_model,
    make_model,
    study_features,
    study_parser,
    write_study,
)
from model_export.datasets.wide_set import family_of

DESCRIPTORS = ("size", "fpfh")
NEW = "sketched/xpbd"
MIN_MEAN_GAIN = 0.005
MAX_DROP = -0.01
SEED = 0


def fits(family: np.ndarray, new: str = NEW, seed: int = SEED) -> list[dict[str, Any]]:
    """Every fit to make: for each older family held out, *without*, *with* and *swapped*
    (see the module); then the new family held out, fitted on every older one."""
    names = [f for f in np.unique(family) if f != new]
    fresh = np.flatnonzero(family == new)
    rng = np.random.default_rng(seed)
    out = []
    for held in names:
        test = np.flatnonzero(family == held)
        base = np.flatnonzero((family != held) & (family != new))
        keep = np.sort(rng.permutation(base)[: max(len(base) - len(fresh), 0)])
        for name, train in (("without", base), ("with", np.concatenate([base, fresh])),
                            ("swapped", np.concatenate([keep, fresh]))):  # fmt: skip
            out.append({"held_out": held, "fit": name, "train": train, "test": test})
    if len(fresh):
        out.append({"held_out": new, "fit": "older families", "test": fresh,
                    "train": np.flatnonzero(family != new)})  # fmt: skip
    return out


def score(make: Callable[[], BaseEstimator], x: np.ndarray, labels: np.ndarray,
          fit: dict[str, Any]) -> dict[str, Any]:  # fmt: skip
    """The fit's accuracy on its held-out rows, over all and per class."""
    model = fit_model(make(), x[fit["train"]], labels[fit["train"]])
    truth = labels[fit["test"]]
    right = model.predict(x[fit["test"]]) == truth
    per_class = {str(c): round(float(right[truth == c].mean()), 4) for c in np.unique(truth)}
    return {"accuracy": round(float(right.mean()), 4), "per_class": per_class}


def family_rows(x: np.ndarray, labels: np.ndarray, family: np.ndarray,
                make: Callable[[], BaseEstimator], workers: int = 1
                ) -> list[dict[str, Any]]:  # fmt: skip
    """One row per fit: the family held out, the fit, its sizes and its scores."""
    todo = fits(family)
    scores = Parallel(n_jobs=workers)(delayed(score)(make, x, labels, f) for f in todo)
    return [{"held_out": f["held_out"], "fit": f["fit"], "captures_fitted": int(len(f["train"])),
             "captures_scored": int(len(f["test"])), **s}
            for f, s in zip(todo, scores, strict=True)]  # fmt: skip


def verdict(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The gains of *with* and *swapped* over *without*, per older family held out and on the
    mean, and whether the rule takes the family in."""
    acc = {(r["held_out"], r["fit"]): r["accuracy"] for r in rows}
    held = [h for h, f in acc if f == "without"]
    gain = {h: round(acc[(h, "with")] - acc[(h, "without")], 4) for h in held}
    swapped = {h: round(acc[(h, "swapped")] - acc[(h, "without")], 4) for h in held}
    mean = float(np.mean(list(gain.values()))) if gain else 0.0
    return {
        "gain_with": gain,
        "gain_swapped": swapped,
        "mean_gain_with": round(mean, 4),
        "mean_gain_swapped": round(float(np.mean(list(swapped.values()))), 4) if swapped else 0.0,
        "adopt": bool(gain) and mean >= MIN_MEAN_GAIN and min(gain.values()) >= MAX_DROP,
    }


def markdown(r: dict[str, Any]) -> str:
    v = r["verdict"]
    lines = [
        "# The sketched family: what a third kind of design gains on the families held out",
        "",
        "**Synthetic data only** (the wide training set). Run: `python -m "
        f"model_export.evaluation.sketched_family` ({r['seconds']:.0f} s on 2 cores, features "
        f"cached). {r['what']}",
        "",
        "| held out (captures) | fit | captures fitted | accuracy | per class |",
        "|---|---|---|---|---|",
    ]
    for row in r["rows"]:
        per = ", ".join(f"{c} {a:.2f}" for c, a in row["per_class"].items())
        lines.append(f"| {row['held_out']} ({row['captures_scored']}) | {row['fit']} "
                     f"| {row['captures_fitted']} | {row['accuracy']:.3f} | {per} |")  # fmt: skip
    gains = "; ".join(f"{h} {g:+.3f}" for h, g in v["gain_with"].items())
    swapped = "; ".join(f"{h} {g:+.3f}" for h, g in v["gain_swapped"].items())
    lines += [
        "",
        f"- *with* over *without*: {gains}; mean **{v['mean_gain_with']:+.3f}**.",
        f"- *swapped* (the same size as *without*) over *without*: {swapped}; mean "
        f"**{v['mean_gain_swapped']:+.3f}**.",
        f"- Rule (fixed before the run): mean gain of *with* >= {MIN_MEAN_GAIN}, none below "
        f"{MAX_DROP}. Verdict: **{'adopt' if v['adopt'] else 'leave out'}** the sketched family.",
    ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = study_parser(__doc__, Path("reports/sketched_family.json"))
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    started = time.perf_counter()
    features, tags, _, labels, _ = study_features(a)
    x = features[:, columns(DESCRIPTORS)]
    rows = family_rows(x, labels, family_of(tags), lambda: make_model("mlp5", 0.0), a.workers)
    report = {
        "what": "The default recipe (encoder + size + FPFH, seed ensemble of five MLPs) on the "
        f"wide set's {len(labels)} captures, each older design family held out and fitted "
        "without the sketched family, with it, or with it in place of as many older captures; "
        "then the sketched family held out.",
        "rows": rows,
        "verdict": verdict(rows),
        "seconds": round(time.perf_counter() - started, 1),
    }
    write_study(report, a.out, markdown(report))
    return report


if __name__ == "__main__":
    main()
