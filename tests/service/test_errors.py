"""One home for errors: every code is declared once, mapped to a status, and documented."""

import json
import re

import pytest

from service.api.errors import status_of
from service.errors import ERROR_CODES, ClientError, ServerError, error_types
from tests.conftest import REPO


def test_every_error_type_has_its_own_code():
    assert len(ERROR_CODES) == len(set(ERROR_CODES)) == len(error_types())
    assert all(re.fullmatch(r"[a-z_]+", code) for code in ERROR_CODES)


@pytest.mark.parametrize("error", error_types(), ids=lambda e: e.code)
def test_client_errors_are_4xx_and_server_faults_are_5xx(error):
    status = status_of(error)
    if issubclass(error, ClientError):
        assert 400 <= status < 500
    else:
        assert issubclass(error, ServerError) and 500 <= status < 600


def test_the_openapi_document_lists_exactly_the_modules_codes():
    doc = json.loads((REPO / "openapi" / "openapi.json").read_text())
    code = doc["components"]["schemas"]["ErrorResponse"]["properties"]["code"]
    assert sorted(code["enum"]) == sorted(ERROR_CODES)


def test_the_readme_table_lists_every_code_with_its_status():
    readme = (REPO / "README.md").read_text()
    rows = re.findall(r"^\| (\d{3}) \| `([a-z_]+)` \|", readme, flags=re.MULTILINE)
    assert {code: int(status) for status, code in rows} == {
        e.code: status_of(e) for e in error_types()
    }
