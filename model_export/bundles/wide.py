"""The default bundle: the pretrained encoder, frozen, and a classifier chosen on garment
families it never saw.

    python -m model_export.bundles.wide --wide data/wide_set --encoder-bundle bundles/paper \
        --out bundles/default

Fitted on the wide training set (`model_export.datasets.wide_set`) and nothing else. Every
candidate (which descriptors join the encoder's feature, which linear model, which C) is scored
by **leave one family out** on that set: each held-out group is a design family and solver
(sewn/XPBD, sewn/mass-spring, 3-D rest shapes, inflated sketches) or a rig (the product's, the
second profile), fitted on the rest. The candidate with the best mean held-out accuracy is
fitted on all of it, its probabilities those of the logistic regression itself, or calibrated
(sigmoids fitted on the same held-out groups, one temperature, or a temperature that rises
with the input's distance from the training features: `service.pipeline.novelty`), whichever
has the lower expected calibration error on families held out in a nested loop (so that they
are honest on families a model did not see, not only on new items). The cross-design
benchmark's sources, the foreign meshes above all, reach no fit and no choice here.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from joblib import Parallel, delayed
from scipy.optimize import minimize_scalar
from sklearn.base import BaseEstimator, clone
from sklearn.calibration import CalibratedClassifierCV
from sklearn.ensemble import HistGradientBoostingClassifier
from sklearn.linear_model import LogisticRegression
from sklearn.neural_network import MLPClassifier
from sklearn.pipeline import Pipeline, make_pipeline
from sklearn.preprocessing import StandardScaler
from tqdm import tqdm

from model_export.bundles.features import parallel_features
from model_export.bundles.novelty import fit_novelty, item_splits
from model_export.bundles.scoring import expected_calibration_error, softmax_nll
from model_export.bundles.svm import linear_svm
from model_export.bundles.write import write_bundle
from model_export.datasets.wide_set import family_groups, family_of, load_shard, shard_paths
from model_export.garments.hanging import GARMENT_CLASSES
from model_export.training.quantize import quantized
from service.bundle import load_bundle, sha256_file
from service.pipeline.descriptors import DESCRIPTORS, SIZE_BANDS
from service.pipeline.encoder import FEATURE_DIM
from service.pipeline.ensemble import MeanLogits, SeedEnsemble

DESCRIPTOR_SETS: tuple[tuple[str, ...], ...] = ((), ("size",), ("fpfh",), ("size", "fpfh"))
MODELS = ("svm", "logreg")
# Models whose regularisation is `make_model`'s own (no C): the MLP, its seed ensemble, and the
# wider ensembles of model_export.evaluation.ensemble_variants.
WITHOUT_C = ("mlp", "mlp5", "mlp10", "mlp5-bagged", "mlp5+trees", "mlp5+logreg")
PROBABILISTIC = ("logreg", *WITHOUT_C)  # models with probabilities (and logits) of their own
ENSEMBLE_SEEDS = 5
C_GRID = (0.001, 0.003, 0.01, 0.03, 0.1)
# "none": a logistic regression's own probabilities; "sigmoid": per class, fitted on each
# held-out group in turn, the group models averaged; "temperature": one temperature for the
# logistic regression's logits, fitted on the predictions for every group by a model that never
# saw it (so it is the temperature of families unseen); "novelty": a temperature rising with the
# input's distance from the training features, fitted on family and item hold-outs
# (`model_export.bundles.novelty`).
CALIBRATIONS = ("none", "sigmoid", "temperature", "novelty")
TEMPERATURE_BOUNDS = (0.05, 20.0)
WIDTH = {"size": 7 + SIZE_BANDS, "fpfh": 66}
# Where the wide set lies and where its features are cached (per shard and encoder hash), for
# every command that reads them.
WIDE_ROOT = Path("data/wide_set")
FEATURE_CACHE = Path("data/cache/wide_features")
TEST_TIME_CACHE = Path("data/cache/test_time")
QUANTIZED_TEXT = (
    "int8 dynamic quantisation of the paper bundle's float32 encoder (onnxruntime "
    "quantize_dynamic, QInt8 weights; model_export.training.quantize); the issue-12 check on "
    "the replicas: python -m model_export.evaluation.quantization "
    "(reports/quantization_replicas.md)"
)

Split = tuple[np.ndarray, np.ndarray]


@dataclass(frozen=True)
class Candidate:
    descriptors: tuple[str, ...]
    model: str
    C: float

    @property
    def name(self) -> str:
        features = f"encoder{''.join('+' + d for d in self.descriptors)}"
        if self.model in WITHOUT_C:  # no C: its regularisation is `make_model`'s
            return f"{features} {self.model}"
        return f"{features} {self.model} C={self.C:g}"


def boosted_trees(seed: int = 0) -> HistGradientBoostingClassifier:
    """The gradient-boosted trees of `model_export.evaluation.model_variants` (200 rounds)."""
    return HistGradientBoostingClassifier(max_iter=200, learning_rate=0.1, early_stopping=False,
                                          random_state=seed)  # fmt: skip


def make_model(model: str, C: float) -> BaseEstimator:
    """An untrained classifier on standardised features: a linear SVM or logistic regression
    of that C, "mlp", the multi-layer perceptron of `model_export.evaluation.model_variants`
    (one hidden layer of 256, L2 1e-2, early stopping on a tenth of the fit; C unused), "mlp5",
    `ENSEMBLE_SEEDS` of those MLPs from seeds 0, 1, ... (`pipeline.ensemble`), or one of the
    wider ensembles of `model_export.evaluation.ensemble_variants`: "mlp10" (twice the seeds),
    "mlp5-bagged" (each seed on a bootstrap of the rows), "mlp5+trees" and "mlp5+logreg" (the
    mean logits of the seed ensemble and gradient-boosted trees, or the logistic regression of
    C = 0.03)."""
    if model == "svm":
        return linear_svm(C)
    if model not in WITHOUT_C:
        return make_pipeline(StandardScaler(), LogisticRegression(C=C, max_iter=5000))
    mlp = MLPClassifier(hidden_layer_sizes=(256,), alpha=1e-2, early_stopping=True,
                        max_iter=300, random_state=0)  # fmt: skip
    seeds = SeedEnsemble(mlp, ENSEMBLE_SEEDS)
    final: BaseEstimator = {
        "mlp": mlp,
        "mlp5": seeds,
        "mlp10": SeedEnsemble(mlp, 2 * ENSEMBLE_SEEDS),
        "mlp5-bagged": SeedEnsemble(mlp, ENSEMBLE_SEEDS, bootstrap=True),
        "mlp5+trees": MeanLogits((seeds, boosted_trees())),
        "mlp5+logreg": MeanLogits((seeds, LogisticRegression(C=0.03, max_iter=5000))),
    }[model]  # fmt: skip
    return make_pipeline(StandardScaler(), final)


def fit_model(model: BaseEstimator, x: np.ndarray, labels: np.ndarray) -> BaseEstimator:
    """`model` (from `make_model`) fitted on (x, labels). The MLP's early stopping holds out a
    tenth of the fit, and sklearn refuses a held-out part of fewer than two rows: a fit of ten
    rows or fewer (a fold of a small replica set) holds out two rows instead. Any larger fit is
    untouched."""

    def last(m: BaseEstimator) -> BaseEstimator:
        final = m.steps[-1][1] if isinstance(m, Pipeline) else m
        if isinstance(final, MeanLogits):  # its first model's (the MLPs come first)
            final = final.estimators[0]
        return final.estimator if isinstance(final, SeedEnsemble) else final  # its members'

    mlp = last(model)
    if (isinstance(mlp, MLPClassifier) and mlp.early_stopping
            and np.ceil(mlp.validation_fraction * len(labels)) < 2):  # fmt: skip
        if len(labels) < 4:
            raise ValueError(f"an MLP needs at least 4 rows to fit, got {len(labels)}")
        model = clone(model)
        last(model).set_params(validation_fraction=1.5 / len(labels))  # its ceiling: two rows
    return model.fit(x, labels)


def columns(descriptors: tuple[str, ...], encoder: bool = True) -> np.ndarray:
    """Columns of the full feature matrix (encoder, then every one of `DESCRIPTORS` in order)
    that a bundle naming `descriptors` computes, in the order it computes them (without the
    encoder's for a descriptor-only baseline)."""
    start = {}
    at = FEATURE_DIM
    for d in DESCRIPTORS:
        start[d] = at
        at += WIDTH[d]
    parts = [np.arange(FEATURE_DIM)] if encoder else []
    parts += [np.arange(start[d], start[d] + WIDTH[d]) for d in descriptors]
    return np.concatenate(parts)


def part_slices(descriptors: tuple[str, ...]) -> list[slice]:
    """The ranges, within `columns(descriptors)`, of the encoder's columns and then each
    descriptor's."""
    out, at = [slice(0, FEATURE_DIM)], FEATURE_DIM
    for d in descriptors:
        out.append(slice(at, at + WIDTH[d]))
        at += WIDTH[d]
    return out


def family_splits(groups: dict[str, np.ndarray]) -> list[Split]:
    """(train, test) index pairs: each group held out in turn, fitted on everything else."""
    return [(np.flatnonzero(~g), np.flatnonzero(g)) for g in groups.values()]


def held_out_accuracy(
    features: np.ndarray, labels: np.ndarray, groups: dict[str, np.ndarray], c: Candidate
) -> dict[str, float]:
    """Accuracy on every held-out group of a candidate fitted on the rest."""
    x = features[:, columns(c.descriptors)]
    out = {}
    for name, g in groups.items():
        model = fit_model(make_model(c.model, c.C), x[~g], labels[~g])
        out[name] = float((model.predict(x[g]) == labels[g]).mean())
    return out


def fit_recipe(x: np.ndarray, labels: np.ndarray, groups: dict[str, np.ndarray], c: Candidate,
               calibration: str, items: np.ndarray | None = None, workers: int = 1
               ) -> BaseEstimator:  # fmt: skip
    """The candidate fitted on all of `x`, its probabilities calibrated as named (`items`, one
    name per row, for the novelty temperature's item hold-outs, whose fits run `workers` at a
    time)."""
    if calibration == "novelty":
        if c.model not in PROBABILISTIC or items is None:
            raise ValueError("the novelty temperature scales a logistic regression's or an "
                             "MLP's logits and needs the items to hold out")  # fmt: skip
        splits = family_splits(groups) + item_splits(items)
        return fit_novelty(lambda: make_model(c.model, c.C), x, labels, splits, workers)
    if calibration == "none":
        if c.model not in PROBABILISTIC:
            raise ValueError(
                "only the logistic regression and the MLP have probabilities of their own"
            )
        return fit_model(make_model(c.model, c.C), x, labels)
    if calibration == "temperature":
        if c.model != "logreg":
            raise ValueError("a temperature scales a logistic regression's logits")
        held_logits, held_labels = [], []
        for train, test in family_splits(groups):
            part = make_model(c.model, c.C).fit(x[train], labels[train])
            held_logits.append(part.decision_function(x[test]))
            held_labels.append(np.searchsorted(part.classes_, labels[test]))
        model = make_model(c.model, c.C).fit(x, labels)
        t = fit_temperature(np.concatenate(held_logits), np.concatenate(held_labels))
        return with_temperature(model, t)
    if calibration != "sigmoid":
        raise ValueError(f"unknown calibration {calibration!r}; known: {list(CALIBRATIONS)}")
    estimator = CalibratedClassifierCV(
        make_model(c.model, c.C), method="sigmoid", cv=family_splits(groups)
    )
    return estimator.fit(x, labels)


def fit_temperature(logits: np.ndarray, truth: np.ndarray) -> float:
    """The temperature T that minimises the negative log-likelihood of softmax(logits / T)."""

    def nll(log_t: float) -> float:
        return softmax_nll(logits, truth, float(np.exp(log_t)))

    lo, hi = np.log(TEMPERATURE_BOUNDS)
    return float(np.exp(minimize_scalar(nll, bounds=(lo, hi), method="bounded").x))


def with_temperature(model: Pipeline, t: float) -> Pipeline:
    """The fitted scaler + logistic regression with its logits divided by `t`: the same
    estimator type the service already loads, its softmax that of a temperature."""
    lr = model[-1]
    if not isinstance(lr, LogisticRegression) or lr.coef_.shape[0] < 3:
        raise ValueError("a temperature needs a multinomial logistic regression")
    lr.coef_ = lr.coef_ / t
    lr.intercept_ = lr.intercept_ / t
    lr.temperature_ = t  # kept for provenance; predict_proba ignores it
    return model


def held_out_calibration(
    features: np.ndarray,
    labels: np.ndarray,
    groups: dict[str, np.ndarray],
    c: Candidate,
    calibration: str,
    items: np.ndarray | None = None,
    workers: int = 1,
    done: dict[str, dict[str, float]] | None = None,
    checkpoint: Callable[[str, dict[str, float]], None] | None = None,
) -> dict[str, dict[str, float]]:
    """Nested: each group held out, the calibrated recipe fitted on the rest (sigmoids on the
    rest's own groups; the novelty temperature's hold-outs `workers` at a time); accuracy and
    ECE on the held-out group. Groups in `done` are taken as they are; `checkpoint` is told
    each new group's row as soon as it is scored (a long run resumes from them)."""
    x = features[:, columns(c.descriptors)]
    out = dict(done or {})
    for name, g in groups.items():
        if name in out:
            continue
        rest = {k: m[~g] for k, m in groups.items() if k != name}
        inner = {k: m for k, m in rest.items() if m.any() and not m.all()}
        model = fit_recipe(x[~g], labels[~g], inner, c, calibration,
                           None if items is None else items[~g], workers)  # fmt: skip
        proba = model.predict_proba(x[g])
        order = list(model.classes_)
        truth = np.array([order.index(y) for y in labels[g]])
        out[name] = {
            "accuracy": round(float((proba.argmax(1) == truth).mean()), 4),
            "ece": round(expected_calibration_error(proba, truth)[0], 4),
        }
        if checkpoint is not None:
            checkpoint(name, out[name])
    return {name: out[name] for name in groups}


def per_shard(
    root: Path, folder: Path, shards: int | None,
    compute: Callable[[list[np.ndarray]], np.ndarray],
) -> tuple[np.ndarray, dict[str, np.ndarray]]:  # fmt: skip
    """Rows of every stored wide cloud (the first `shards` shards), `compute`d for the shards
    not yet cached under `folder` (one file per shard: a shard never changes once written, and
    the set grows by shards), and the clouds' tags."""
    folder.mkdir(parents=True, exist_ok=True)
    loaded = [(path, *load_shard(path)) for path in shard_paths(root)[:shards]]
    rows: dict[Path, np.ndarray] = {}
    for path, _, tags in loaded:
        stored = folder / path.name
        if stored.exists():
            with np.load(stored) as npz:
                if np.array_equal(npz["index"], tags["index"]):
                    rows[path] = npz["features"]
    missing = [(path, clouds, tags) for path, clouds, tags in loaded if path not in rows]
    if missing:
        computed = compute([c for _, clouds, _ in missing for c in clouds])
        at = 0
        for path, clouds, tags in missing:
            rows[path] = computed[at : at + len(clouds)]
            at += len(clouds)
            np.savez(folder / path.name, features=rows[path], index=tags["index"])
    parts = [tags for _, _, tags in loaded]
    all_tags = {f: np.concatenate([p[f] for p in parts]) for f in parts[0]}
    return np.concatenate([rows[path] for path, _, _ in loaded]), all_tags


def wide_features(
    root: Path,
    encoder_path: Path,
    cache: Path,
    workers: int,
    shards: int | None = None,
    prep_bundle: Path | None = None,
) -> tuple:
    """Features with every descriptor of each stored wide cloud, labels and tags.

    The preprocessing is that of the bundle at `prep_bundle` (default: the encoder's folder;
    a fine-tuned encoder keeps its base bundle's). Cached per shard under the encoder's hash."""
    base = load_bundle(prep_bundle or encoder_path.parent, threads=1)
    prep = replace(base.preprocessing, descriptors=DESCRIPTORS)
    folder = cache / sha256_file(encoder_path)[:12]
    features, tags = per_shard(
        root, folder, shards, lambda clouds: parallel_features(clouds, encoder_path, prep, workers)
    )
    return features, tags, prep


def test_time_features(
    root: Path, encoder: Path, prep: Any, draws: int, turned: bool, cache: Path,
    shards: int | None, workers: int = 2,
) -> np.ndarray:  # fmt: skip
    """(S, 512) encoder features of every stored wide cloud, averaged over `draws` draws
    (`Preprocessing.test_time_samples`, turned in even steps when `turned`); cached per shard
    under the encoder's hash."""
    one = replace(prep, descriptors=(), test_time_samples=draws, test_time_turns=turned)
    folder = cache / sha256_file(encoder)[:12] / f"draws{draws}-turned{int(turned)}"
    features, _ = per_shard(
        root, folder, shards, lambda clouds: parallel_features(clouds, encoder, one, workers)
    )
    return features


def served_features(
    root: Path, encoder_path: Path, cache: Path, workers: int, draws: int, turned: bool,
    quantize: bool, shards: int | None = None,
) -> tuple:  # fmt: skip
    """`wide_features` with the encoder's columns as a bundle serving `encoder_path` computes
    them: over `draws` draws (turned), by the int8 encoder when `quantize`. The descriptors do
    not depend on the encoder: the float32 encoder's cached rows give them. The preprocessing
    returned says how the encoder's cloud is drawn; the path, which encoder file computed the
    encoder's columns."""
    features, tags, prep = wide_features(root, encoder_path, cache, workers, shards)
    served = quantized(encoder_path) if quantize else encoder_path
    if served != encoder_path or draws > 1 or turned:
        features = features.copy()
        features[:, :FEATURE_DIM] = test_time_features(
            root, served, prep, draws, turned, TEST_TIME_CACHE, shards, workers
        )
        prep = replace(prep, test_time_samples=draws, test_time_turns=turned)
    return features, tags, prep, served


def draws_text(samples: int, turns: bool) -> str:
    """How a bundle draws the encoder's cloud, in words (`Preprocessing.test_time_samples`,
    `test_time_turns`)."""
    if samples == 1 and not turns:
        return "one draw of the cloud"
    turned = ", turned each by its share of a turn about the vertical" if turns else ""
    return f"the encoder's feature averaged over {samples} draws of the cloud{turned}"


def test_time_text(prep: Any) -> str:
    """The provenance's words for a bundle's test-time sampling ('' for one draw)."""
    if prep.test_time_samples == 1 and not prep.test_time_turns:
        return ""
    return (
        f"; {draws_text(prep.test_time_samples, prep.test_time_turns)} "
        "(model_export.evaluation.test_time)"
    )


def previous_stopping_rule(path: Path) -> dict[str, Any] | None:
    """The stopping rule of the bundle about to be overwritten, when it stops on turn coverage
    alone (no probability threshold, so no classifier's confidence is in it); else None, and
    `model_export.evaluation.capture_faults` writes a new one."""
    if not path.exists():
        return None
    manifest = json.loads(path.read_text())
    rule = manifest.get("stopping_rule")
    if not rule or float(rule.get("min_top_probability", 1.0)) > 0.0:
        return None
    commit = manifest.get("provenance", {}).get("git_commit", "unknown")
    note = f" (kept from the bundle of commit {commit[:7]}, whose answers chose it)"
    chosen = str(rule.get("chosen_on", ""))
    return {**rule, "chosen_on": chosen if "kept from" in chosen else chosen + note}


def add_wide_arguments(ap: argparse.ArgumentParser) -> None:
    """`--wide` and `--cache`, as every command over the wide set's cached features takes them."""
    ap.add_argument("--wide", type=Path, default=WIDE_ROOT)
    ap.add_argument("--cache", type=Path, default=FEATURE_CACHE)


def study_parser(doc: str | None, out: Path, shards: bool = True) -> argparse.ArgumentParser:
    """The arguments of a command over the wide set's features (`--wide`, `--cache`,
    `--encoder-bundle`, `--out`, and `--shards` for tests), BLAS held to one thread (the
    commands fit many small models side by side)."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawTextHelpFormatter)
    add_wide_arguments(ap)
    ap.add_argument("--encoder-bundle", type=Path, default=Path("bundles/paper"))
    if shards:
        ap.add_argument("--shards", type=int, default=None, help="the first shards only (tests)")
    ap.add_argument("--out", type=Path, default=out)
    return ap


def study_features(a: argparse.Namespace) -> tuple[np.ndarray, dict, Any, np.ndarray, dict]:
    """A study's inputs from its parsed `study_parser` arguments (and `--workers`): the wide set's
    features as the default bundle serves them (int8 encoder, four turned draws), its tags, the
    preprocessing, the labels, and the family groups that are neither empty nor everything."""
    features, tags, prep, _ = served_features(a.wide, a.encoder_bundle / "encoder.onnx", a.cache,
                                              a.workers, 4, True, True, a.shards)  # fmt: skip
    groups = {k: g for k, g in family_groups(tags).items() if g.any() and not g.all()}
    return features, tags, prep, tags["label"].astype(str), groups


def run_grid(features: np.ndarray, labels: np.ndarray, groups: dict[str, np.ndarray],
             workers: int) -> tuple[list[dict[str, Any]], float, Candidate]:  # fmt: skip
    """Every candidate of the grid scored by leave one group out: the table, and the best
    mean with its candidate (the first of equals: simpler candidates come first)."""
    candidates = [Candidate(d, m, C) for d in DESCRIPTOR_SETS for m in MODELS for C in C_GRID]
    jobs = (delayed(held_out_accuracy)(features, labels, groups, c) for c in candidates)
    accuracies = Parallel(n_jobs=workers)(tqdm(jobs, total=len(candidates), desc="candidates"))
    table: list[dict[str, Any]] = []
    scored: list[tuple[float, Candidate]] = []
    for c, acc in zip(candidates, accuracies, strict=True):
        mean = float(np.mean(list(acc.values())))
        scored.append((mean, c))
        table.append({"candidate": c.name, "held_out": acc, "mean": round(mean, 4)})
        print(f"  {c.name:36s} mean held-out {mean:.3f}", flush=True)
    best_mean, best = max(scored, key=lambda r: r[0])
    return table, best_mean, best


def grid_of(manifest: dict[str, Any], configurations: int, other_set: bool = False
            ) -> tuple[list[dict[str, Any]], float, Candidate]:  # fmt: skip
    """`run_grid`'s answer as a bundle fitted on the same wide set recorded it (the grid's own
    rows only: a row of the MLP is left out), or, with `other_set`, as one fitted on another
    (a grown) wide set did: its table then scores that set's held-out groups."""
    fitted = manifest["provenance"]["classifier"]
    if fitted["configurations"] != configurations and not other_set:
        raise ValueError(f"that grid saw {fitted['configurations']} configurations, "
                         f"not these {configurations}")  # fmt: skip
    table = [
        r
        for r in fitted["candidates"]
        if not r["candidate"].endswith(tuple(f" {m}" for m in WITHOUT_C))
    ]
    grid = fitted.get("grid", fitted["recipe"])
    best = Candidate(tuple(grid["descriptors"]), grid["model"], float(grid["C"]))
    return table, float(next(r["mean"] for r in table if r["candidate"] == best.name)), best


def calibration_options(model: str) -> list[str]:
    """The calibrations a model can take: a logistic regression every one, the MLP all but the
    single temperature (`with_temperature` rescales a linear model's weights), an SVM the
    sigmoids alone (it has no probabilities of its own)."""
    if model == "logreg":
        return list(CALIBRATIONS)
    if model in WITHOUT_C:
        return [k for k in CALIBRATIONS if k != "temperature"]
    return ["sigmoid"]


def write_study(report: dict[str, Any], out: Path, markdown: str | None = None) -> None:
    """A study's JSON at `out`, and its markdown beside it (`.md`) when given."""
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=1) + "\n")
    if markdown is not None:
        out.with_suffix(".md").write_text(markdown)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = study_parser(__doc__, Path("bundles/default"), shards=False)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--test-time-samples", type=int, default=1,
                    help="the encoder's feature averaged over this many draws of each cloud "
                    "(Preprocessing.test_time_samples), in fitting and in the bundle")  # fmt: skip
    ap.add_argument(
        "--test-time-turns",
        action="store_true",
        help="each draw turned by its share of a turn (Preprocessing.test_time_turns)",
    )
    ap.add_argument(
        "--quantize",
        action="store_true",
        help="ship the encoder int8 dynamically quantised (model_export.training.quantize), "
        "its features the ones fitted on",
    )
    ap.add_argument(
        "--model",
        choices=("grid", *WITHOUT_C),
        default="grid",
        help="grid: the grid's best candidate; mlp: the MLP (`make_model`), which "
        "model_export.evaluation.model_variants' rule chose; mlp5: its seed ensemble, which "
        "model_export.evaluation.mlp_variants' rule chose; the others: the ensembles that "
        "model_export.evaluation.ensemble_variants scores; each on the grid's descriptors",
    )
    ap.add_argument(
        "--grid-from",
        type=Path,
        default=None,
        help="a bundle.json fitted on the same wide set: its grid's table and choice are taken "
        "instead of running the grid again",
    )
    ap.add_argument(
        "--grid-of-another-set",
        action="store_true",
        help="take --grid-from's choice though it was fitted on another wide set (a smaller one "
        "this set grew from); bundle.json records the configurations its grid saw",
    )
    ap.add_argument(
        "--calibration",
        choices=CALIBRATIONS,
        default=None,
        help="take this calibration instead of choosing one by nested held-out ECE (the "
        "nested loop, the run's longest part, is then skipped and bundle.json says so)",
    )
    a = ap.parse_args(argv)
    started = time.perf_counter()
    encoder_path = a.encoder_bundle / "encoder.onnx"
    features, tags, full_prep, served = served_features(
        a.wide, encoder_path, a.cache, a.workers, a.test_time_samples, a.test_time_turns, a.quantize
    )
    labels = tags["label"].astype(str)
    groups = family_groups(tags)
    if a.grid_from is None:
        table, best_mean, best = run_grid(features, labels, groups, a.workers)
        grid_configurations = len(labels)
    else:
        recorded = json.loads(a.grid_from.read_text())
        table, best_mean, best = grid_of(recorded, len(labels), a.grid_of_another_set)
        fitted = recorded["provenance"]["classifier"]
        grid_configurations = int(fitted.get("grid", {}).get("configurations",
                                                             fitted["configurations"]))  # fmt: skip
    chosen = best
    if a.model in WITHOUT_C:
        chosen = Candidate(best.descriptors, a.model, 0.0)
        acc = held_out_accuracy(features, labels, groups, chosen)
        best_mean = float(np.mean(list(acc.values())))
        table.append({"candidate": chosen.name, "held_out": acc, "mean": round(best_mean, 4)})
        print(f"  {chosen.name:36s} mean held-out {best_mean:.4f}", flush=True)
    options = calibration_options(chosen.model)
    items = tags["item"].astype(str)
    if a.calibration is not None:
        if a.calibration not in options:
            raise SystemExit(f"a {chosen.model} takes the calibrations {options}")
        calibrations: dict[str, dict[str, dict[str, float]]] = {}
        calibration = a.calibration
        why = f"{calibration}: fixed by --calibration, not chosen here (no nested figures)"
    else:
        calibrations = {k: held_out_calibration(features, labels, groups, chosen, k, items,
                                                a.workers) for k in options}  # fmt: skip
        mean_ece = {k: float(np.mean([v["ece"] for v in r.values()]))
                    for k, r in calibrations.items()}  # fmt: skip
        calibration = min(options, key=lambda k: mean_ece[k])
        why = (f"{calibration}: the lower mean held-out ECE of {options} (nested leave one "
               "family out; sigmoids fitted per class on each held-out group in turn)")  # fmt: skip
    x = features[:, columns(chosen.descriptors)]
    estimator = fit_recipe(x, labels, groups, chosen, calibration, items, a.workers)
    prep = replace(full_prep, descriptors=chosen.descriptors)
    paper = json.loads((a.encoder_bundle / "bundle.json").read_text())
    selection = "leave one family out: mean accuracy over the held-out groups"
    if chosen.model in WITHOUT_C:
        study = {"mlp": "model_variants", "mlp5": "mlp_variants"}.get(
            chosen.model, "ensemble_variants"
        )
        selection += (
            f" (the descriptors by the linear grid; the {chosen.model} by the rule of "
            f"model_export.evaluation.{study}, reports/{study}.md)"
        )
    if grid_configurations != len(labels):
        selection += f"; the grid as recorded on {grid_configurations} of these configurations"
    provenance = {
        "what": "default bundle: the paper bundle's pretrained encoder, frozen, with descriptors "
        f"{list(chosen.descriptors)} and a {chosen.model} fitted on the wide training set, chosen "
        "by leave-one-family-out accuracy (model_export.bundles.wide)"
        + test_time_text(full_prep)
        + ("; the encoder int8 quantised" if a.quantize else ""),
        "encoder": {
            **paper["provenance"]["encoder"],
            "from_bundle": str(a.encoder_bundle),
            **(
                {"quantized": QUANTIZED_TEXT, "float32_sha256": sha256_file(encoder_path)}
                if a.quantize
                else {}
            ),
        },
        "classifier": {
            "data": "synthetic: the wide training set (model_export.datasets.wide_set): sewn "
            "patterns of the wide ranges, 3-D rest shapes"
            + (", inflated sketches" if (family_of(tags) == "sketched/xpbd").any() else "")
            + ", XPBD and mass-spring cloth, the product's rig and the second sensor profile; "
            "fused by the service pipeline, 2,048 points stored per capture",
            "configurations": int(len(labels)),
            "items": int(len(set(tags["item"].tolist()))),
            "per_class": dict(Counter(labels.tolist())),
            "per_group": {k: int(v.sum()) for k, v in groups.items()},
            "chosen": chosen.name,
            "recipe": {
                "descriptors": list(chosen.descriptors),
                "model": chosen.model,
                "C": chosen.C,
                "calibration": calibration,
            },  # fmt: skip
            "selection": selection,
            "grid": {
                "descriptors": list(best.descriptors),
                "model": best.model,
                "C": best.C,
                "configurations": grid_configurations,
            },  # fmt: skip
            "candidates": table,
            "held_out_calibrated": calibrations,
            "calibration": why,
        },
    }
    kept_rule = previous_stopping_rule(a.out / "bundle.json")
    write_bundle(a.out, served, estimator, prep, provenance, "default", GARMENT_CLASSES)
    if kept_rule is not None:  # a rule of turn coverage only: it outlives the classifier
        manifest = json.loads((a.out / "bundle.json").read_text())
        manifest["stopping_rule"] = kept_rule
        (a.out / "bundle.json").write_text(json.dumps(manifest, indent=2) + "\n")
    seconds = time.perf_counter() - started
    print(f"chosen: {chosen.name} (mean held-out {best_mean:.3f}); {seconds:.0f} s")
    for k, by_group in calibrations.items():
        for g, v in by_group.items():
            print(f"  {k}: held out {g}: accuracy {v['accuracy']:.3f}, ECE {v['ece']:.3f}")
    return provenance


if __name__ == "__main__":
    main()
