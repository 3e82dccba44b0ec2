"""The load and soak script, run briefly: a real uvicorn, clients mixing good captures and bad
inputs; every answer is one the request may get, and the report says so."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import yaml

from tests.conftest import REPO


@pytest.mark.slow
def test_a_short_soak_gets_only_expected_answers_and_reports_rss(tiny_bundle, tmp_path):
    out = tmp_path / "soak.json"
    cmd = [sys.executable, str(REPO / "benchmarks" / "soak.py"), "--clients", "3",
           "--minutes", "0.25", "--bundle", str(tiny_bundle), "--out", str(out)]  # fmt: skip
    subprocess.run(cmd, cwd=REPO, check=True, timeout=300, capture_output=True)
    report = json.loads(out.read_text())
    assert report["failures"] == 0, report["failure_examples"]
    assert report["good_answered"] > 0
    assert report["by_status"].get("422", 0) + report["by_status"].get("415", 0) > 0
    assert set(report["by_status"]) <= {"200", "415", "422", "503"}
    assert report["exit_code"] == 0
    rss = report["rss_mb"]
    assert 0 < rss["after_warm_up_min"] <= rss["after_warm_up_max"] <= rss["peak"]
    assert isinstance(rss["drift"], float) and report["malloc_arena_max"] == "2"


def test_every_way_of_running_the_service_sets_two_malloc_arenas():
    lines = {"Dockerfile": "MALLOC_ARENA_MAX=2",
             "deploy/garment-classifier.service": "MALLOC_ARENA_MAX=2",
             "scripts/serve.sh": 'MALLOC_ARENA_MAX="${MALLOC_ARENA_MAX:-2}"'}  # fmt: skip
    for path, line in lines.items():
        assert line in (REPO / path).read_text(), path
    docs = yaml.safe_load_all((REPO / "deploy" / "kubernetes.yaml").read_text())
    (deployment,) = [d for d in docs if d["kind"] == "Deployment"]
    (container,) = deployment["spec"]["template"]["spec"]["containers"]
    assert {"name": "MALLOC_ARENA_MAX", "value": "2"} in container["env"]
