"""The start-up warm-up leaves nothing for the first request to compile."""

from __future__ import annotations

import json
import subprocess
import sys

from tests.conftest import REPO

# Run in a fresh interpreter: compiled specialisations are process-wide, so other tests in this
# process could have compiled them already.
_KINDS = """
import json
from service.bundle import load_bundle
from service.pipeline import fpfh, neighbours, normals, segment, surface
from service.settings import DEFAULT_BUNDLE
from service.warmup import warm_up
warm_up(load_bundle(DEFAULT_BUNDLE, threads=1))
kinds = {(str(s[0].dtype), s[0].mutable) for s in segment._region_pixels.signatures}
fpfh_kernels = [fpfh._grid, fpfh._neighbours, fpfh._spfh, fpfh._fpfh]
surface_kernels = [surface._block_lookup, surface._kept_cubes, surface._zero_crossings]
print(json.dumps({"segment": sorted(kinds), "surface": [len(k.signatures) for k in surface_kernels],
                  "fpfh": [len(k.signatures) for k in fpfh_kernels],
                  "knn": len(neighbours._grid_knn.signatures),
                  "normals": len(normals._normals.signatures)}))
"""


def test_the_warm_up_compiles_segmentation_for_every_kind_of_depth_array_surface_and_fpfh():
    # A request's stack is a read-only view of its body, a session's frames are writable; both
    # come as millimetres or metres. Each kind is its own compiled specialisation, about a
    # second of the first request that brings it.
    out = subprocess.run([sys.executable, "-c", _KINDS], cwd=REPO, capture_output=True,
                         text=True, timeout=300, check=True)  # fmt: skip
    compiled = json.loads(out.stdout.strip().splitlines()[-1])
    kinds = {tuple(k) for k in compiled["segment"]}
    assert kinds >= {("uint16", True), ("uint16", False), ("float32", True), ("float32", False)}
    # The surface extraction's passes meet one kind of grid: compiled (or loaded) at start-up too.
    assert compiled["surface"] == [1, 1, 1]
    # So are the default bundle's FPFH descriptor's passes.
    assert compiled["fpfh"] == [1, 1, 1, 1]
    # And the encoder's neighbour search, and the descriptors' normals.
    assert compiled["knn"] == 1
    assert compiled["normals"] == 1
