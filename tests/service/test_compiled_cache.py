"""The compiled segmentation is cached on disk where it may be, compiled in process where not."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from tests.conftest import REPO

# Segment the warm-up's sphere in a fresh interpreter (compiled specialisations are process-wide)
# and say where its machine code came from, with a digest of the crops it gave.
_SEGMENT = """
import hashlib, json
from service.pipeline import segment
from service.pipeline.flow import segment_capture
from service.pipeline.segment import Region
from service.warmup import sphere_capture
crops = segment_capture(sphere_capture(), Region())
digest = hashlib.sha256()
for crop in crops:
    digest.update(crop.depth_m.tobytes())
    digest.update(crop.points_m.tobytes())
stats = segment._region_pixels.stats
print(json.dumps({"cache": type(segment._region_pixels._cache).__name__,
                  "hits": sum(stats.cache_hits.values()),
                  "misses": sum(stats.cache_misses.values()),
                  "digest": digest.hexdigest()}))
"""


def _segment(**env: str) -> dict:
    out = subprocess.run([sys.executable, "-c", _SEGMENT], cwd=REPO, capture_output=True,
                         text=True, timeout=300, check=True, env={**os.environ, **env})  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_second_process_loads_the_compiled_segmentation_from_the_cache_with_the_same_crops(
    tmp_path: Path,
):
    first = _segment(NUMBA_CACHE_DIR=str(tmp_path))
    second = _segment(NUMBA_CACHE_DIR=str(tmp_path))
    assert first["cache"] == second["cache"] == "FunctionCache"
    assert first["misses"] >= 1 and first["hits"] == 0  # compiled, then written
    assert second["hits"] >= 1 and second["misses"] == 0  # loaded, not compiled
    assert second["digest"] == first["digest"]
    assert any(tmp_path.rglob("*.nbi"))


def test_where_no_cache_can_be_written_segmentation_is_compiled_in_process_with_the_same_crops(
    tmp_path: Path,
):
    cached = _segment(NUMBA_CACHE_DIR=str(tmp_path))
    # No locator that finds a place for a module's cache: numba refuses `cache=True` there
    # (a read-only image with no writable home), and the decorator falls back to no cache.
    uncached = _segment(NUMBA_CACHE_LOCATOR_CLASSES="ZipCacheLocator")
    assert uncached["cache"] == "NullCache"
    assert uncached["digest"] == cached["digest"]
