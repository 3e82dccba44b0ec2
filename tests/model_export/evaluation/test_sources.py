"""The benchmark caches' code digest: it follows the code that makes a capture, and not the
modules that only turn a feature into probabilities."""

from __future__ import annotations

from model_export.evaluation import sources


def test_the_digest_follows_capture_code_but_not_classifier_only_modules(monkeypatch, tmp_path):
    pipeline = tmp_path / "service" / "pipeline"
    pipeline.mkdir(parents=True)
    (pipeline / "fusion.py").write_text("fuse = 1\n")
    (pipeline / "ensemble.py").write_text("members = 5\n")
    monkeypatch.setattr(sources, "_PACKAGES", tmp_path)
    before = sources.code_digest(b"seed", ("service/pipeline/*.py",))
    assert sources.code_digest(b"other seed", ("service/pipeline/*.py",)) != before
    (pipeline / "ensemble.py").write_text("members = 10\n")
    assert sources.code_digest(b"seed", ("service/pipeline/*.py",)) == before
    (pipeline / "fusion.py").write_text("fuse = 2\n")
    assert sources.code_digest(b"seed", ("service/pipeline/*.py",)) != before
    assert {p.rsplit("/", 1)[1] for p in sources._CLASSIFIER_ONLY} == {
        "classifier.py",
        "ensemble.py",
        "novelty.py",
    }
