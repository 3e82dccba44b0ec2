import numpy as np

from model_export.bundles.svm import fit_svm
from model_export.evaluation.protocol import leave_one_garment_out, protocol_folds
from model_export.garments.hanging import GARMENT_CLASSES
from service.pipeline.classifier import GarmentClassifier


def _data(separable: bool, seed: int = 0):
    rng = np.random.default_rng(seed)
    labels, items, feats = [], [], []
    for ci, c in enumerate(GARMENT_CLASSES):
        for item in range(3):
            for _ in range(6):
                labels.append(c)
                items.append(f"{c}-{item}")
                signal = np.eye(16)[ci] * (12.0 if separable else 0.0)
                feats.append(signal + rng.normal(size=16))
    return np.array(feats, np.float32), np.array(labels), np.array(items)


def test_each_fold_holds_out_exactly_one_item_per_class():
    _, labels, items = _data(True)
    folds = protocol_folds(labels, items)
    assert len(folds) == 3
    for test in folds:
        assert sorted(set(labels[test])) == sorted(GARMENT_CLASSES)
        assert len(set(items[test])) == len(GARMENT_CLASSES)
    assert np.array_equal(np.sum(folds, axis=0), np.ones(len(labels)))


def test_protocol_scores_separable_classes_perfectly_and_noise_near_chance():
    x, y, items = _data(True)
    good = leave_one_garment_out(x, y, items, GARMENT_CLASSES, grid=(0.1, 1.0))
    assert good.overall == 1.0
    np.testing.assert_allclose(np.diag(good.confusion), 1.0)
    x, y, items = _data(False, seed=1)
    bad = leave_one_garment_out(x, y, items, GARMENT_CLASSES, grid=(0.1,))
    assert bad.overall < 0.5
    np.testing.assert_allclose(bad.confusion.sum(axis=1), 1.0)


def test_c_is_chosen_without_ever_fitting_on_the_held_out_items(monkeypatch):
    import model_export.bundles.svm as svm
    import model_export.evaluation.protocol as protocol

    x, y, items = _data(False, seed=2)
    rows = np.arange(len(y), dtype=np.float32)[:, None]
    fitted: list[set[int]] = []
    real = protocol.linear_svm

    class Recording:
        """The real SVM, told which rows (column 0) each fit was given."""

        def __init__(self, C: float) -> None:
            self.model = real(C)

        def fit(self, xr, yr):
            fitted.append(set(xr[:, 0].astype(int).tolist()))
            self.model.fit(xr[:, 1:], yr)
            return self

        def predict(self, xr):
            return self.model.predict(xr[:, 1:])

    monkeypatch.setattr(protocol, "linear_svm", Recording)  # the outer fits
    monkeypatch.setattr(svm, "linear_svm", Recording)  # the C search's inner fits
    grid = (0.01, 1.0)
    protocol.leave_one_garment_out(np.hstack([rows, x]), y, items, GARMENT_CLASSES, grid=grid)
    folds = protocol_folds(y, items)
    # Per outer fold: len(grid) x (inner folds) fits for C, then the final fit on the training part.
    per_fold = len(grid) * (len(folds) - 1) + 1
    assert len(fitted) == per_fold * len(folds)
    for r, test in enumerate(folds):
        train = set(np.flatnonzero(~test).tolist())
        fits = fitted[r * per_fold : (r + 1) * per_fold]
        assert fits[-1] == train
        assert all(f < train for f in fits[:-1])  # inner fits leave a training item out


def test_calibrated_svm_probabilities_follow_the_bundle_class_order():
    x, y, items = _data(True)
    fit = fit_svm(x, y, items, grid=(0.1,))
    clf = GarmentClassifier(fit.estimator, GARMENT_CLASSES)
    proba = clf.probabilities(x)
    np.testing.assert_allclose(proba.sum(axis=1), 1.0)
    predicted = np.array(GARMENT_CLASSES)[proba.argmax(axis=1)]
    assert (predicted == y).mean() > 0.95
