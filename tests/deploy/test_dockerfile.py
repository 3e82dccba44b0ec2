"""A lint of the Dockerfile in the spirit of hadolint's rules (no container engine runs here)."""

from __future__ import annotations

import re
import subprocess

from tests.conftest import REPO

LINES = [ln.strip() for ln in (REPO / "Dockerfile").read_text().splitlines()]
INSTRUCTIONS = [ln for ln in LINES if ln and not ln.startswith("#")]


def _joined() -> list[str]:
    out, cur = [], ""
    for ln in INSTRUCTIONS:
        cur += ln.rstrip("\\") + " "
        if not ln.endswith("\\"):
            out.append(cur.strip())
            cur = ""
    return out


def test_the_base_image_is_pinned_to_a_tag_and_python_3_11():
    (base,) = [i for i in _joined() if i.startswith("FROM ")]
    image = base.split()[1]
    assert ":" in image and not image.endswith(":latest")  # DL3006, DL3007
    assert image.startswith("python:3.11")


def test_apt_installs_without_recommends_and_cleans_its_lists():
    for run in (i for i in _joined() if i.startswith("RUN ") and "apt-get install" in i):
        assert "--no-install-recommends" in run and "-y" in run  # DL3015, DL3014
        assert "rm -rf /var/lib/apt/lists/*" in run  # DL3009
    # Every Debian package the setup script installs for open3d is in the image too.
    setup = (REPO / "scripts" / "setup.sh").read_text()
    for pkg in re.findall(r":(lib[\w.-]+)", setup):
        assert any(pkg in i for i in _joined()), pkg


def test_it_runs_as_a_non_root_user_pip_keeps_no_cache_and_the_healthcheck_asks_ready():
    joined = _joined()
    users = [i.split()[1] for i in joined if i.startswith("USER ")]
    assert users and users[-1] not in ("root", "0")  # DL3002
    for run in (i for i in joined if i.startswith("RUN ") and "pip install" in i):
        assert "--no-cache-dir" in run  # DL3042
    assert not any(i.startswith("ADD ") for i in joined)  # DL3020: COPY, never ADD
    (health,) = [i for i in joined if i.startswith("HEALTHCHECK ")]
    assert "/v2/health/ready" in health
    assert any(i.startswith("COPY bundles") for i in joined)


def test_the_container_smoke_script_parses_and_the_build_context_is_only_what_is_copied():
    script = REPO / "scripts" / "container_smoke.sh"
    subprocess.run(["bash", "-n", str(script)], check=True)
    ignore = (REPO / ".dockerignore").read_text().split()
    copied = {"pyproject.toml", "README.md", "service", "model_export", "bundles"}
    assert ignore[ignore.index("*") + 1 :][: len(copied)] == [f"!{c}" for c in
        ("pyproject.toml", "README.md", "service", "model_export", "bundles")]  # fmt: skip
    for line in (REPO / "Dockerfile").read_text().splitlines():
        if line.startswith("COPY "):
            assert set(line.split()[1:-1]) <= copied, line
