"""Property-based run of schemathesis against the app's own OpenAPI document.

Bounded examples per operation; checks: no 5xx, responses match their
documented schema, content type and status code.
"""

import tempfile

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import (
    content_type_conformance,
    not_a_server_error,
    response_schema_conformance,
    status_code_conformance,
)

from app.api import create_app
from app.settings import Settings

_DIR = tempfile.mkdtemp(prefix="heightcut-schemathesis-")
APP = create_app(Settings(data_dir=_DIR, auth=False, max_active_jobs=1000, max_upload_bytes=1 << 20))
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


@pytest.mark.slow  # 15 s: keeps the default run under 5 minutes
@schema.parametrize()
@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
def test_api_conforms_to_openapi(case):
    case.call_and_validate(
        checks=[not_a_server_error, response_schema_conformance, content_type_conformance, status_code_conformance]
    )
