"""RFC 9457 problem responses and the exception handlers that produce them."""

from __future__ import annotations

import sqlalchemy as sa
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.api.models import ProblemModel
from app.db import DatabaseUnavailable
from app.views import problem

PROBLEM = "application/problem+json"


class ApiError(Exception):
    def __init__(self, status: int, kind: str, title: str, detail: str, headers: dict | None = None, errors=None):
        self.status, self.kind, self.title, self.detail = status, kind, title, detail
        self.headers = headers or {}
        self.errors = errors


def problem_response(
    status: int,
    kind: str,
    title: str,
    detail: str,
    instance: str | None = None,
    headers: dict | None = None,
    errors=None,
) -> JSONResponse:
    body = problem(kind, title, status, detail)
    if instance:
        body["instance"] = instance
    if errors:
        body["errors"] = errors
    return JSONResponse(body, status_code=status, media_type=PROBLEM, headers=headers)


def field_errors(exc: ValidationError | RequestValidationError) -> list[dict]:
    out = []
    for e in exc.errors():
        out.append(
            {"loc": [str(x) for x in e.get("loc", ())], "msg": str(e.get("msg", "")), "type": str(e.get("type", ""))}
        )
    return out


def first_error(errors: list[dict]) -> str:
    if not errors:
        return "invalid request"
    e = errors[0]
    return f"{'.'.join(e['loc']) or 'body'}: {e['msg']}"


NOT_FOUND = {"model": ProblemModel, "description": "Not found (or owned by another key)."}
ERR = {
    401: {"model": ProblemModel, "description": "Missing or invalid API key."},
    503: {"model": ProblemModel, "description": "Job database unavailable; retry after Retry-After seconds."},
}


def install_handlers(app: FastAPI) -> None:
    """Every error the app raises becomes a problem+json response."""

    @app.exception_handler(ApiError)
    async def _api_error(request: Request, exc: ApiError):
        return problem_response(exc.status, exc.kind, exc.title, exc.detail, request.url.path, exc.headers, exc.errors)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException):
        titles = {404: "Not found", 405: "Method not allowed"}
        headers = dict(getattr(exc, "headers", None) or {})
        if exc.status_code == 405:
            headers["Allow"] = ", ".join(allowed_methods(app, request))
        return problem_response(
            exc.status_code,
            "http",
            titles.get(exc.status_code, "HTTP error"),
            str(exc.detail),
            request.url.path,
            headers,
        )

    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, exc: RequestValidationError):
        errs = field_errors(exc)
        return problem_response(422, "validation", "Invalid request", first_error(errs), request.url.path, errors=errs)

    @app.exception_handler(DatabaseUnavailable)
    async def _db_down(request: Request, exc: DatabaseUnavailable):
        return _unavailable(request)

    @app.exception_handler(sa.exc.OperationalError)
    async def _db_op(request: Request, exc: sa.exc.OperationalError):
        return _unavailable(request)

    @app.exception_handler(sa.exc.InterfaceError)
    async def _db_if(request: Request, exc: sa.exc.InterfaceError):
        return _unavailable(request)


def allowed_methods(app: FastAPI, request: Request) -> list[str]:
    """Every method some route answers at this path (Starlette's 405 names only the first route's)."""
    path = request.url.path
    methods: set[str] = set()

    def walk(routes) -> None:
        for route in routes:
            inner = getattr(route, "original_router", None)  # an included router
            if inner is not None:
                walk(inner.routes)
            elif getattr(route, "methods", None) and route.path_regex.match(path):
                methods.update(route.methods)

    walk(app.router.routes)
    return sorted(methods)


def _unavailable(request: Request) -> JSONResponse:
    return problem_response(
        503,
        "unavailable",
        "Service unavailable",
        "the job database is not reachable; retry shortly",
        request.url.path,
        {"Retry-After": "5"},
    )
