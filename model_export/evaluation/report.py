"""Tables I-III of the paper beside ours, confusion figures, evaluation.json and evaluation.md.

The paper's numbers are copied from its text (Stria & Hlavac, IROS 2018, Tables I-III) and are
measured on real ASUS Xtion data; ours are measured on the synthetic replicas. Every table says
which is which.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from model_export.bundles.wide import draws_text
from model_export.evaluation.protocol import ProtocolResult
from model_export.garments.hanging import GARMENT_CLASSES

PAPER = "paper (real data)"
OURS = "ours (synthetic replica)"
DISPLAY = {"pants": "Pants", "shorts": "Shorts", "shirt": "Shirts", "tshirt": "T-shirts",
           "towel": "Towels"}  # fmt: skip
METHODS = {
    "default_bundle": "Default bundle (encoder + descriptors, wide set)",
    "paper_bundle": "Paper bundle (encoder + SVM, replicas)",
    "wide_encoder": "Encoder alone, wide set",
    "wide_fpfh_size": "Size + FPFH alone, wide set",
    "ours": "Ours: pretrained k-NN encoder + SVM",
    "default_recipe": "Default bundle's recipe (see above), fitted on the replicas",
    "fpfh": "FPFH (mean+std pooled) + SVM",
    "d2": "D2 shape distribution + SVM",
    "random_encoder": "Random-weights encoder + SVM",
    "depth_cnn": "Per-view depth CNN + majority vote",
}
DATASET_TITLES = {
    "random_grasp": "Table I analogue: randomly grasped garments (per-class accuracy)",
    "lowest_point": "Table II analogue: garments regrasped for the lowest point (confusion)",
    "mixed": "Table III analogue: lowest point + unfolding point (confusion)",
}

# Table I: columns pants, shorts, shirt, tshirt, towel, overall.
PAPER_TABLE_I = {
    "RF [7]": (0.47, 0.73, 0.82, 0.80, 0.72, 0.75),
    "dCNN [9]": (0.60, 0.53, 0.84, 0.76, 0.48, 0.70),
    "RF+dCNN [10]": (0.56, 0.67, 0.88, 0.90, 0.78, 0.82),
    "Ours [Stria & Hlavac]": (0.89, 0.70, 0.91, 0.84, 0.39, 0.82),
}
# Tables II and III: rows true, columns predicted, in the paper's order.
PAPER_CONFUSION_ORDER = ("shirt", "shorts", "pants", "tshirt")
PAPER_TABLE_II = ((0.88, 0.01, 0.02, 0.09), (0.00, 0.90, 0.00, 0.10), (0.03, 0.03, 0.94, 0.00),
                  (0.02, 0.03, 0.00, 0.95))  # fmt: skip
PAPER_TABLE_III = ((0.83, 0.00, 0.03, 0.14), (0.00, 0.85, 0.02, 0.13), (0.06, 0.02, 0.89, 0.03),
                   (0.07, 0.03, 0.03, 0.87))  # fmt: skip
PAPER_OVERALL = {"random_grasp": 0.82, "lowest_point": 0.92, "mixed": 0.86}


def paper_numbers() -> dict[str, Any]:
    """The paper's results in the JSON layout of ours."""
    names = GARMENT_CLASSES
    table_i = {m: {"overall": v[-1], "per_class": dict(zip(names, v[:-1], strict=True))}
               for m, v in PAPER_TABLE_I.items()}  # fmt: skip

    def confusion(rows: tuple) -> dict[str, Any]:
        return {"classes": list(PAPER_CONFUSION_ORDER), "confusion": [list(r) for r in rows]}

    return {
        "random_grasp": table_i,
        "lowest_point": {"overall": PAPER_OVERALL["lowest_point"], **confusion(PAPER_TABLE_II)},
        "mixed": {"overall": PAPER_OVERALL["mixed"], **confusion(PAPER_TABLE_III)},
    }


def _clean(x: float) -> float | None:
    return None if x is None or math.isnan(x) else round(float(x), 4)


def result_json(result: ProtocolResult) -> dict[str, Any]:
    """overall and per_class (0-1), the row-normalised confusion and the C per fold."""
    return {
        "overall": _clean(result.overall),
        "overall_fold_mean": _clean(result.fold_mean),
        "per_class": {c: _clean(v) for c, v in result.per_class.items()},
        "classes": list(result.classes),
        "confusion": [[round(float(v), 4) for v in row] for row in result.confusion],
        "chosen_c": list(result.chosen_c),
    }


def _fmt(x: float | None) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.2f}"


def table_i(methods: dict[str, ProtocolResult]) -> str:
    """Per-class and overall accuracy of every method beside the paper's Table I."""
    names = GARMENT_CLASSES
    lines = ["| Source | Method | " + " | ".join(DISPLAY[n] for n in names) + " | Overall |",
             "|---|---|" + "---|" * (len(names) + 1)]  # fmt: skip
    for method, values in PAPER_TABLE_I.items():
        lines.append(f"| {PAPER} | {method} | " + " | ".join(_fmt(v) for v in values) + " |")
    for key, r in methods.items():
        cells = [_fmt(r.per_class.get(n, float("nan"))) for n in names] + [_fmt(r.overall)]
        lines.append(f"| {OURS} | {METHODS[key]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def confusion_table(rows: np.ndarray, classes: tuple[str, ...], title: str) -> str:
    """A confusion matrix as markdown, in the paper's class order."""
    order = [c for c in PAPER_CONFUSION_ORDER if c in classes]
    idx = [classes.index(c) for c in order]
    lines = [f"| {title}: True \\ Pred. | " + " | ".join(DISPLAY[c] for c in order) + " |",
             "|---|" + "---|" * len(order)]  # fmt: skip
    for i, c in zip(idx, order, strict=True):
        lines.append(f"| {DISPLAY[c]} | " + " | ".join(_fmt(rows[i, j]) for j in idx) + " |")
    return "\n".join(lines)


def overall_table(dataset: str, methods: dict[str, ProtocolResult]) -> str:
    """Overall accuracy of every method and the paper's."""
    lines = ["| Source | Method | Overall |", "|---|---|---|",
             f"| {PAPER} | Ours [Stria & Hlavac] | {_fmt(PAPER_OVERALL[dataset])} |"]  # fmt: skip
    lines += [f"| {OURS} | {METHODS[k]} | {_fmt(r.overall)} |" for k, r in methods.items()]
    return "\n".join(lines)


def plot_confusions(
    dataset: str, methods: dict[str, ProtocolResult], path: Path, title: str | None = None
) -> Path:
    """One row-normalised confusion matrix per method, ours first."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(methods), figsize=(3.4 * len(methods), 3.6), squeeze=False)
    for ax, (key, r) in zip(axes[0], methods.items(), strict=True):
        ax.imshow(r.confusion, vmin=0, vmax=1, cmap="Blues")
        ticks = [DISPLAY[c] for c in r.classes]
        ax.set_xticks(range(len(ticks)), ticks, rotation=45, ha="right", fontsize=7)
        ax.set_yticks(range(len(ticks)), ticks, fontsize=7)
        for (i, j), v in np.ndenumerate(r.confusion):
            ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=6,
                    color="white" if v > 0.6 else "black")  # fmt: skip
        ax.set_title(f"{METHODS[key]}\noverall {r.overall:.2f}", fontsize=7)
        ax.set_xlabel("predicted", fontsize=7)
        ax.set_ylabel("true", fontsize=7)
    fig.suptitle(title or f"{dataset}: {OURS}, leave-one-garment-out", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def recipe_sentence(recipe: dict[str, Any] | None) -> str:
    """' The default bundle's recipe: ...' as the evaluation ran it, or '' without one."""
    if recipe is None:
        return ""
    sampling = draws_text(int(recipe.get("test_time_samples", 1)),
                          bool(recipe.get("test_time_turns", False)))  # fmt: skip
    return (f" The default bundle's recipe, run through the same folds with its own C: the "
            f"encoder + {' + '.join(recipe['descriptors']) or 'no descriptor'}, "
            f"{recipe['model']} with C = {recipe['C']}, {sampling}.")  # fmt: skip


def write_markdown(report: dict[str, Any], results: dict, path: Path, figures: dict) -> Path:
    """reports/evaluation.md: what was measured on what, the tables and the pictures."""
    s = report["settings"]
    c = report["compute"]
    stages = ", ".join(f"{k.replace('_', ' ')} {v:.0f} s" for k, v in c["stages_s"].items())
    out = [
        "# Evaluation on the synthetic replicas (Stria & Hlavac, IROS 2018, Sec. IV)",
        "",
        "**The data are synthetic.** Every number marked *" + OURS + "* is measured on replicas "
        "of the paper's datasets made here: parametric sewing-pattern garments hung by an XPBD "
        "cloth solver and rendered by a virtual Kinect-class depth sensor (`model_export."
        "replicas`), fused by the service's own pipeline. Numbers marked *" + PAPER + "* are "
        "copied from the paper, measured on real ASUS Xtion captures of real garments; the two "
        "are not comparable as a benchmark, only as a sanity check of the method's behaviour.",
        "",
        f"Run: `{report['command']}`. Protocol: leave one garment per class out, C by inner "
        "leave-one-out (`model_export.evaluation.protocol`); accuracies pooled over every held-out "
        "configuration (`overall_fold_mean` in the JSON is the plain mean over iterations). "
        "Capture settings: "
        f"{s['capture']['width_px']}x{s['capture']['height_px']} px, every "
        f"{s['capture']['views_stride']}-th view; items per class "
        f"{s['items_per_class'] or 'all'}, configurations per item "
        f"{s['configs_per_item'] or 'all'}. Encoder: bundle `{report['bundle']['id']}` "
        f"({report['bundle']['encoder_note']}).{recipe_sentence(report.get('default_recipe'))}",
        "",
        f"Compute: {c['workers']} worker process(es) on a 2-core CPU; this run took "
        f"{c['total_s']:.0f} s ({stages}), rendering {c['configurations_rendered_this_run']} "
        f"configurations and taking {c['configurations_from_cache']} from the cache of fused "
        "clouds; measured cost per configuration and the estimate for the full replicas are in "
        "`evaluation.json` under `compute`.",
    ]
    for dataset, methods in results.items():
        counts = report["counts"][dataset]
        size = f"{counts['configurations']} configurations of {counts['items']} items."
        out += ["", f"## {DATASET_TITLES[dataset]}", "", size, ""]
        if dataset == "random_grasp":
            out.append(table_i(methods))
        else:
            out.append(overall_table(dataset, methods))
            paper_rows = np.array(PAPER_TABLE_II if dataset == "lowest_point" else PAPER_TABLE_III)
            ours = methods["ours"]
            out += ["", confusion_table(paper_rows, PAPER_CONFUSION_ORDER, PAPER), "",
                    confusion_table(ours.confusion, ours.classes, OURS)]  # fmt: skip
        out += ["", f"![{dataset} confusion](figures/{figures[dataset].name})"]
    out += ["", "## Calibration of the SVM probabilities (ours)", "",
            "The shipped classifier (`model_export.bundles.svm.fit_svm`: C by its own item-grouped "
            "CV, "
            "sigmoid-calibrated LinearSVC) fitted on each fold's training items; its argmax "
            "accuracy differs a little from the protocol's plain LinearSVC in the tables above.",
            "", "| Dataset | ECE | accuracy of argmax |", "|---|---|---|"]  # fmt: skip
    out += [f"| {d} | {v['ece']:.3f} | {v['accuracy']:.2f} |" for d, v in report["ece"].items()]
    out += ["", f"![reliability](figures/{figures['reliability'].name})"]
    t = report.get("sensor_transfer")
    if t:
        src, tgt = t["source"], t["target"]
        out += ["", "## Sensor transfer", "",
                f"Dataset `{t['dataset']}`. Source: {src['resolution']}, requested "
                f"{src['requested_distance_m']:.2f} m, used {src['actual_distance_m_min']:.2f}-"
                f"{src['actual_distance_m_max']:.2f} m (pushed back in "
                f"{100 * src['pushed_back_fraction']:.0f}% of captures so the garment fits). "
                f"Target: {tgt['resolution']}, requested {tgt['requested_distance_m']:.2f} m, "
                f"used {tgt['actual_distance_m_min']:.2f}-{tgt['actual_distance_m_max']:.2f} m. "
                f"Mean distances {src['actual_distance_m_mean']:.2f} m and "
                f"{tgt['actual_distance_m_mean']:.2f} m; where the source camera was pushed "
                f"back the two ranges overlap. {t['configurations']} configurations: one "
                f"configuration is {1 / max(1, t['configurations']):.3f} of accuracy, so small "
                "drops are within noise.",
                "", "| Method | source->source | target->target | source->target | drop |",
                "|---|---|---|---|---|"]  # fmt: skip
        for key, v in t["methods"].items():
            out.append(f"| {METHODS[key]} | {_fmt(v['source_in_domain'])} | "
                       f"{_fmt(v['target_in_domain'])} | {_fmt(v['source_to_target'])} | "
                       f"{v['drop']:+.2f} |")  # fmt: skip
    b = report.get("default_bundle")
    if b:
        out += ["", "## The evaluated bundle (the paper bundle, rewritten)", "", _bundle_text(b)]
        checks = b["checks"]
        if checks:
            out += ["", "Garments the SVM never saw (extra sets: other seeds, 36 views a turn, "
                    "every class under random, lowest-point and unfolding grasps):", "",
                    _check_table(checks)]  # fmt: skip
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(out) + "\n")
    return path


def _bundle_text(b: dict[str, Any]) -> str:
    extra = ", ".join(f"`{p}` ({v['configurations']})" for p, v in b["extra_sets"].items())
    return (
        f"`{b['path']}` keeps the evaluated encoder; its calibrated SVM is fitted on all "
        f"{sum(b['replica_datasets'].values())} replica "
        f"configurations{' and the extra sets ' + extra if extra else ''}: "
        f"{b['configurations']} captures of {b['items']} items, C = {b['C']:g} by "
        f"item-grouped CV (CV accuracy {b['cv_accuracy_by_C'][str(b['C'])]:.2f}). Its "
        "`bundle.json` carries this run's summary under `provenance.evaluation`."
    )


def _check_table(checks: dict[str, Any]) -> str:
    rows = [("SVM on the replicas only, all extra sets", checks["replica_svm_on_extra_sets"])]
    rows += [(f"SVM on the replicas and the other extra sets, `{p}` held out", v)
             for p, v in checks["cross_check_each_extra_set_held_out"].items()]  # fmt: skip
    names = [n for n in DISPLAY if n in rows[0][1]["per_class"]]
    lines = ["| Fitted on, tested on | " + " | ".join(DISPLAY[n] for n in names)
             + " | Overall |", "|---|" + "---|" * (len(names) + 1)]  # fmt: skip
    for title, v in rows:
        cells = [_fmt(v["per_class"].get(n)) for n in names] + [_fmt(v["overall"])]
        lines.append(f"| {title} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_json(report: dict[str, Any], path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=1, allow_nan=False) + "\n")
    return path
