"""The committed OpenAPI document: the app's schema plus the `meta` part's JSON schema."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from fastapi import FastAPI

from service.api.schemas import ClassifyMeta

OPENAPI_PATH = Path(__file__).resolve().parents[2] / "openapi" / "openapi.json"


def document(app: FastAPI) -> dict[str, Any]:
    """The app's OpenAPI schema, with ClassifyMeta documented as the `meta` part's content."""
    schema = app.openapi()
    meta_schema = ClassifyMeta.model_json_schema(ref_template="#/components/schemas/{model}")
    components = schema.setdefault("components", {}).setdefault("schemas", {})
    for name, sub in meta_schema.pop("$defs", {}).items():
        components.setdefault(name, sub)
    components["ClassifyMeta"] = meta_schema
    body = schema["paths"]["/v1/classify"]["post"]["requestBody"]["content"]
    media = body["multipart/form-data"]
    media["encoding"] = {
        "meta": {"contentType": "application/json"},
        "depth": {"contentType": "application/octet-stream, image/png"},
    }
    ref = media["schema"]["$ref"].rsplit("/", 1)[-1]
    form = components[ref]
    # The part is a JSON document (the encoding says so): described by its schema, not as a
    # string, so that a contract test generates metas, not arbitrary text.
    form["properties"]["meta"] = {
        "$ref": "#/components/schemas/ClassifyMeta",
        "description": "The capture's intrinsics, depth unit and poses: a JSON object, sent as a "
        "form field or a file part (encoding contentType application/json).",
    }
    return schema


def install_openapi(app: FastAPI) -> None:
    """Serve `document(app)` at /openapi.json, built once."""
    app.openapi_schema = None
    schema = document(app)
    app.openapi = lambda: schema  # type: ignore[method-assign]


def render(app: FastAPI) -> str:
    """The document as the committed file holds it."""
    return json.dumps(document(app), indent=2, sort_keys=True) + "\n"
