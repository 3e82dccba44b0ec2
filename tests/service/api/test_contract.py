"""Contract tests from the OpenAPI document: schemathesis generates requests for every route; none
may get a 5xx, and every answer must match the document (status, content type, body schema).

The generated classify requests are repaired where JSON Schema cannot speak (a depth stack that
fits the meta, rotations that are rotations: `benchmarks/contract.py`), and most of them must then
reach the pipeline. Schemathesis's check that schema-valid data is accepted is left out: the
pipeline's answer to a capture with no garment in view is a documented 422."""

from __future__ import annotations

import pytest
import schemathesis
from fastapi.testclient import TestClient

from benchmarks.contract import fuzz
from service.api.app import create_app
from service.settings import Settings

EXAMPLES = 25


@pytest.fixture(scope="module")
def api_schema(tiny_bundle):
    app = create_app(Settings(bundle_dir=tiny_bundle))
    with TestClient(app):  # runs the lifespan: the bundle is loaded and warmed up
        yield schemathesis.openapi.from_asgi("/openapi.json", app)


def test_generated_requests_get_no_5xx_and_answers_match_the_document(api_schema):
    operations = [op.ok() for op in api_schema.get_all_operations()]
    assert len(operations) >= 13
    counts = {f"{op.method.upper()} {op.path}": fuzz(op, EXAMPLES, derandomize=True)
              for op in operations}  # fmt: skip
    statuses = {name: {int(s) for s in c if s.isdigit()} for name, c in counts.items()}
    assert all(s < 500 for codes in statuses.values() for s in codes), statuses
    assert statuses["GET /v2/health/ready"] == {200}
    for route in ("POST /v1/classify", "POST /v1/classify/points"):
        sent = sum(n for s, n in counts[route].items() if s.isdigit())
        assert counts[route]["reached_pipeline"] / sent >= 0.5, counts[route]
