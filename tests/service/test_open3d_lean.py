"""The service imports open3d without plotly and Dash, and its open3d still works."""

from __future__ import annotations

import json
import subprocess
import sys

from tests.conftest import REPO

# A fresh interpreter: this test process may have imported open3d whole already.
_SERVICE = """
import json, sys
import numpy as np
import service.api.app  # every service module that uses open3d
from service.open3d_lean import o3d
from service.pipeline.descriptors import oriented_points
points, normals = oriented_points(np.random.default_rng(0).uniform(0, 0.3, (500, 3)))
try:
    o3d.visualization.draw_plotly([])
    refused = ""
except RuntimeError as exc:
    refused = str(exc)
loaded = [m for m in ("dash", "plotly", "flask", "werkzeug") if m in sys.modules]
unit = bool(np.allclose(np.linalg.norm(normals, axis=1), 1))
print(json.dumps({"loaded": loaded, "points": len(points), "unit": unit, "refused": refused}))
"""


def test_the_service_imports_open3d_without_its_plotting_front_end():
    out = subprocess.run([sys.executable, "-c", _SERVICE], cwd=REPO, capture_output=True,
                         text=True, timeout=300, check=True)  # fmt: skip
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["loaded"] == []
    # open3d's own kernels (voxel grid, normals) run as before ...
    assert got["points"] > 10 and got["unit"]
    # ... and its plotting refuses with a sentence, not an AttributeError deep in Dash.
    assert "not available in the service" in got["refused"]


def test_an_open3d_imported_before_the_service_is_kept_whole():
    script = (
        "import sys, open3d; import service.open3d_lean as lean; "
        "print(lean.o3d is open3d, 'dash' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True,
                         text=True, timeout=300, check=True)  # fmt: skip
    assert out.stdout.split() == ["True", "True"]
