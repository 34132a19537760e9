"""Request and response bodies of the HTTP API (they define ``openapi.yaml``)."""

from __future__ import annotations

from typing import Annotated, Any, Literal
from urllib.parse import urlsplit

from pydantic import AfterValidator, BaseModel, ConfigDict, Field

from pipeline.params import JobParams


def _callback_url(url: str) -> str:
    if any(ch.isspace() or ord(ch) < 0x20 or ord(ch) == 0x7F for ch in url):
        raise ValueError("a callback URL has no spaces or control characters")
    parts = urlsplit(url)
    if parts.scheme not in ("http", "https") or not parts.hostname:
        raise ValueError("a callback URL is http(s)://host[:port]/path")
    try:
        parts.port  # noqa: B018 (raises on a bad port)
    except ValueError:
        raise ValueError("a callback URL's port is a number in [0, 65535]") from None
    return url


#: An absolute http(s) URL with a host (its address is checked separately, :mod:`app.callbacks`).
CallbackUrl = Annotated[
    str,
    Field(min_length=8, max_length=2000, json_schema_extra={"format": "uri"},
          description="Called with POST on completion, signed per Standard Webhooks (HMAC-SHA256)."),
    AfterValidator(_callback_url),
]


#: An RFC 3339 UTC time with milliseconds.
DateTime = Annotated[str, Field(json_schema_extra={"format": "date-time"}, examples=["2026-12-15T20:31:07.123Z"])]
#: A URL relative to the API (absolute in webhooks when a public base URL is set).
UriRef = Annotated[str, Field(json_schema_extra={"format": "uri-reference"})]


class ProblemModel(BaseModel):
    """RFC 9457 problem details."""

    type: str = Field(description="URI naming the kind of problem.")
    title: str
    status: int
    detail: str
    instance: str | None = None
    errors: list[dict[str, Any]] | None = Field(None, description="Field errors of a refused request body.")


class BBox(BaseModel):
    min: list[float] = Field(description="Minimum corner, input units.")
    max: list[float] = Field(description="Maximum corner, input units.")


class MeshOut(BaseModel):
    id: str
    sha256: str = Field(description="sha256 of the uploaded bytes.")
    format: str = Field(description="Format sniffed from the bytes: stl, obj, ply, off, glb, gltf, 3mf.")
    size_bytes: int
    triangles: int = Field(description="Triangles after cleaning.")
    vertices: int
    bounding_box: BBox
    bodies: int = Field(description="Connected bodies.")
    watertight: bool
    created_at: DateTime


class ProgressOut(BaseModel):
    stage: str | None = Field(description="queued, load, facesets, segment, deform, mold (or print), "
                              "repair (removal rounds), export, certify, or a final status.")
    percent: float = Field(ge=0, le=100, description="Progress of the current stage.")
    overall_percent: float = Field(ge=0, le=100, description="Progress of the whole job, over all stages.")
    message: str | None
    updated_at: DateTime | None


class ArtifactOut(BaseModel):
    name: str
    media_type: str
    size: int
    sha256: str
    url: UriRef


class ReasonOut(BaseModel):
    check: str = Field(description="c1, c2, shell, deviation, watertight, volume, overlap, cast_overlap, cavity, "
                       "removal (or incomplete).")
    detail: str
    where: dict[str, Any] = Field(description="Segment or piece ids and points (input units).")


class VerdictOut(BaseModel):
    manufacturable: bool | None = Field(
        description="Every check of the outputs passed (report.json's verdict has the measurements); "
        "null when the run stopped before there was a mold to check.")
    reasons: list[ReasonOut]


class JobOut(BaseModel):
    id: str
    status: Literal["queued", "running", "succeeded", "failed", "canceled"]
    mesh_id: str
    params: JobParams
    progress: ProgressOut
    attempts: int = Field(description="Attempts started (a worker that died counts).")
    created_at: DateTime
    started_at: DateTime | None
    finished_at: DateTime | None
    error: ProblemModel | None = None
    artifacts: list[ArtifactOut] = []
    callback_url: str | None = None
    callback_status: str | None = None
    from_job: str | None = None
    verdict: VerdictOut | None = Field(
        None, description="Of a succeeded job: whether the mold can be made. A job that ran to the end "
        "succeeds either way; read this.")
    links: dict[str, UriRef] = Field(description="self, cancel; report and bundle once succeeded.")


class WebhookPayload(BaseModel):
    """The body POSTed to a job's ``callback_url`` when it finishes (Standard Webhooks headers:
    ``webhook-id``, ``webhook-timestamp``, ``webhook-signature: v1,<base64 HMAC-SHA256>``)."""

    type: Literal["job.succeeded", "job.failed", "job.canceled"]
    timestamp: DateTime
    data: JobOut


class ReportVerdict(VerdictOut):
    measured: dict[str, Any] = Field(description="The numbers behind every check, failed or not.")


class Report(BaseModel):
    """``report.json`` (schema_version 2): the verdict first, then what each stage did.
    Sections of stages that did not run are absent; new keys may be added within a version."""

    model_config = ConfigDict(extra="allow")
    verdict: ReportVerdict
    schema_version: int = Field(description="Changes when a key is renamed or removed.")
    unit: Literal["mm", "cm", "m", "in"]
    warnings: list[str] = Field(description="Plausibility warnings, e.g. a size unlikely for the unit.")
    scale: dict[str, float] = Field(description="factor applied by target_size and the longest side after it.")
    params: JobParams
    input: dict[str, Any] = Field(description="The cleaned input: counts, bounding box, bodies, what cleaning removed.")
    facesets: dict[str, Any]
    pieces: int | None = Field(None, description="Segments (mold and mill pieces, or print parts).")
    energy: dict[str, Any] | None = Field(None, description="total (null when a hard constraint is violated), "
                                          "finite_part, seam, label_cost, hard_violations: seam edges where "
                                          "Eq. 4 fails or that border a face marked in its set.")
    timings_s: dict[str, float]


class JobList(BaseModel):
    items: list[JobOut]
    next_cursor: str | None = Field(description="Pass as `cursor` for the next page; null on the last page.")


class JobCreate(BaseModel):
    """Body of ``POST /v1/jobs`` (JSON form)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{
        "mesh_id": "mesh_5f2c8e0a91b3d4e6f7a8",
        "params": {"direction_budget": 300, "unit": "mm", "max_deviation": 0.5},
        "callback_url": "https://shop.example.com/hooks/heightcut",
    }]})
    mesh_id: str = Field(min_length=1, max_length=64)
    params: JobParams = Field(default_factory=lambda: JobParams())
    callback_url: CallbackUrl | None = None
    from_job: str | None = Field(
        None,
        max_length=64,
        description="A succeeded job on the same mesh: segmentation starts from its labeling "
        "(re-run with new constraints).",
    )


class JobForm(BaseModel):
    """The form fields of a multipart ``POST /v1/jobs`` besides the file."""

    model_config = ConfigDict(extra="forbid")
    params: JobParams = Field(default_factory=lambda: JobParams())
    callback_url: CallbackUrl | None = None


class Health(BaseModel):
    status: str
    checks: dict[str, Any] = {}
