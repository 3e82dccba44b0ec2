import json

from openapi_spec_validator import validate

from service.api.app import create_app
from service.api.openapi import OPENAPI_PATH, render
from service.settings import Settings


def test_committed_openapi_matches_the_app(tiny_bundle):
    app = create_app(Settings(bundle_dir=tiny_bundle))
    assert OPENAPI_PATH.read_text() == render(app), (
        "openapi/openapi.json is stale: run python -m service openapi"
    )


def test_openapi_is_a_valid_document_describing_the_multipart_body():
    spec = json.loads(OPENAPI_PATH.read_text())
    validate(spec)
    body = spec["paths"]["/v1/classify"]["post"]["requestBody"]["content"]
    form = body["multipart/form-data"]
    assert form["encoding"]["meta"]["contentType"] == "application/json"
    meta = spec["components"]["schemas"]["ClassifyMeta"]
    assert set(meta["required"]) == {
        "intrinsics",
        "depth_unit",
        "T_world_camera",
        "T_world_gripper",
    }
    responses = spec["paths"]["/v1/classify"]["post"]["responses"]
    assert {"200", "413", "415", "422", "503"} <= set(responses)
