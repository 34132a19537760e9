"""HTTP API v1 (FastAPI): meshes, jobs, progress, cancel, artifacts.

Errors are RFC 9457 ``application/problem+json``. CPU work never runs in a
request handler: uploads are parsed in a separate process (so a 100 MB mesh
neither blocks the event loop nor grows the server's memory) and jobs run in
worker processes through the queue (:mod:`app.worker`). Routes live in
:mod:`app.api.routes`, one module per resource.
"""

from __future__ import annotations

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from app.api.models import JobCreate, JobForm, WebhookPayload
from app.api.problems import PROBLEM, install_handlers
from app.api.routes import artifacts, health, jobs, meshes, samples, viewer
from app.api.security import SecurityHeaders
from app.parsing import ParseLimits, Parser
from app.settings import Settings
from app.worker import Runtime

API_VERSION = "1.0.0"


def create_app(settings: Settings | None = None, runtime: Runtime | None = None) -> FastAPI:
    """The FastAPI application (no workers: those run in ``heightcut worker``)."""
    settings = settings or Settings.from_env()
    parser = Parser(ParseLimits(settings.parse_timeout_s, settings.parse_memory_bytes))

    app = FastAPI(
        title="heightcut",
        version=API_VERSION,
        description=(
            "Decompose a triangle mesh into height-field pieces for multi-piece molds and 3-axis milling "
            "(Herholz, Matusik, Alexa 2015). Upload a mesh, create a job, poll it, download the pieces. "
            "All errors are application/problem+json (RFC 9457)."
        ),
        license_info={"name": "GPL-3.0-or-later", "identifier": "GPL-3.0-or-later"},
        docs_url=None,  # served by app.api.routes.viewer from the package: works offline
        generate_unique_id_function=lambda route: route.name,  # operationId = the route function's name
    )
    app.state.runtime = runtime or Runtime(settings)
    app.state.settings = settings
    app.state.parser = parser
    app.state.key_cache = {}
    install_handlers(app)
    for r in (viewer.router, health.router, meshes.router, samples.router, jobs.router, artifacts.router):
        app.include_router(r)
    viewer.mount_static(app)
    app.add_middleware(SecurityHeaders, viewer_csp=viewer.viewer_csp())
    app.openapi = lambda: _openapi(app)  # type: ignore[method-assign]
    return app


def _openapi(app: FastAPI) -> dict:
    if app.openapi_schema:
        return app.openapi_schema
    doc = get_openapi(title=app.title, version=app.version, description=app.description,
                      routes=app.routes, license_info=app.license_info)
    ref = {"$ref": "#/components/schemas/ProblemModel"}
    for path_item in doc.get("paths", {}).values():
        for op in path_item.values():
            for code, resp in op.get("responses", {}).items():
                if code.isdigit() and int(code) >= 400:
                    resp["content"] = {PROBLEM: {"schema": ref}}
            if op.get("security"):
                op.setdefault("responses", {}).setdefault(
                    "401", {"description": "Missing or invalid API key.", "content": {PROBLEM: {"schema": ref}}})
    schemas = doc.setdefault("components", {}).setdefault("schemas", {})
    schemas.pop("HTTPValidationError", None)
    schemas.pop("ValidationError", None)
    doc["webhooks"] = {"jobFinished": {"post": {
        "summary": "A job finished",
        "description": "Sent to the job's callback_url once it succeeded, failed or was canceled; retried with "
                       "backoff until a 2xx answer. Verify the signature with the secret that "
                       "`heightcut webhook-secret` prints.",
        "requestBody": {"required": True, "content": {"application/json": {
            "schema": {"$ref": "#/components/schemas/WebhookPayload"}}}},
        "responses": {"200": {"description": "Received (any 2xx)."}},
    }}}
    for model in (JobCreate, JobForm, WebhookPayload):  # bodies the routes parse or send themselves
        sch = model.model_json_schema(ref_template="#/components/schemas/{model}")
        for name, sub in sch.pop("$defs", {}).items():
            schemas.setdefault(name, sub)
        schemas[model.__name__] = sch
    app.openapi_schema = doc
    return doc


def write_openapi(app: FastAPI) -> str:
    """The OpenAPI document as YAML text (what ``openapi.yaml`` holds)."""
    import yaml

    return yaml.safe_dump(app.openapi(), sort_keys=False, allow_unicode=True, width=120)
