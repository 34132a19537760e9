"""Streaming upload receiver: raw bodies and multipart, size-capped while streaming.

The body is written to a temporary file chunk by chunk with a running sha256,
so memory does not grow with the upload and an over-size upload is cut off as
soon as it passes the limit (413), not after it was read.
"""

from __future__ import annotations

import hashlib
import os
import uuid
from collections.abc import AsyncIterator
from dataclasses import dataclass, field

from python_multipart.multipart import MultipartParser, parse_options_header


class UploadTooLarge(Exception):
    def __init__(self, limit: int):
        super().__init__(f"the upload is larger than the limit of {limit} bytes")
        self.limit = limit


class BadUpload(Exception):
    """Malformed multipart body or missing file part (400)."""


@dataclass
class Upload:
    """A received upload.

    Attributes
    ----------
    path : str or None
        Temporary file with the mesh bytes (None when no file part was sent).
    size : int
        Bytes of the mesh file.
    sha256 : str
        Hex digest of the mesh file.
    body_sha256 : str
        Hex digest of the whole request body (for idempotency keys).
    fields : dict
        Small form fields of a multipart body (``params``, ``callback_url``).
    """

    path: str | None
    size: int
    sha256: str
    body_sha256: str
    fields: dict[str, str] = field(default_factory=dict)

    def discard(self) -> None:
        if self.path and os.path.exists(self.path):
            os.unlink(self.path)


#: The form fields a multipart job may have besides the file, with their largest size in bytes.
FIELD_LIMITS = {"params": 1 << 20, "callback_url": 2000}
HEADER_LIMIT = 8192  # bytes of one part's headers
PART_LIMIT = 8  # parts of one multipart body


class _Sink:
    def __init__(self, tmp_dir: str):
        self.path = os.path.join(tmp_dir, f"upload-{uuid.uuid4().hex}.part")
        self.fh = open(self.path, "wb")
        self.h = hashlib.sha256()
        self.size = 0

    def write(self, b: bytes) -> None:
        self.fh.write(b)
        self.h.update(b)
        self.size += len(b)

    def close(self) -> None:
        self.fh.close()


async def _counted(stream: AsyncIterator[bytes], limit: int, body_h) -> AsyncIterator[bytes]:
    """Chunks of ``stream``, hashed into ``body_h``; UploadTooLarge past ``limit`` bytes."""
    total = 0
    async for chunk in stream:
        total += len(chunk)
        if total > limit:
            raise UploadTooLarge(limit)
        body_h.update(chunk)
        yield chunk


async def receive(stream: AsyncIterator[bytes], content_type: str, limit: int, tmp_dir: str) -> Upload:
    """Receive a request body into ``tmp_dir``.

    Parameters
    ----------
    stream : async iterator of bytes
        ``request.stream()``.
    content_type : str
        The request's Content-Type; ``multipart/form-data`` is parsed (file
        part named ``file``), anything else is taken as the raw mesh bytes.
    limit : int
        Largest accepted body, bytes.
    tmp_dir : str
        Where the temporary file goes (same filesystem as its destination).

    Raises
    ------
    UploadTooLarge, BadUpload
    """
    os.makedirs(tmp_dir, exist_ok=True)
    body_h = hashlib.sha256()
    ctype, opts = parse_options_header(content_type or "")
    if ctype != b"multipart/form-data":
        sink = _Sink(tmp_dir)
        try:
            async for chunk in _counted(stream, limit, body_h):
                sink.write(chunk)
        except BaseException:
            sink.close()
            os.unlink(sink.path)
            raise
        sink.close()
        return Upload(sink.path, sink.size, sink.h.hexdigest(), body_h.hexdigest())

    boundary = opts.get(b"boundary")
    if not boundary:
        raise BadUpload("multipart/form-data without a boundary")
    state: dict = {"headers": {}, "hname": b"", "hval": b"", "name": None, "sink": None, "buf": None}
    fields: dict[str, str] = {}
    sinks: list[_Sink] = []

    state["parts"] = 0

    def on_part_begin():
        state["headers"], state["name"], state["sink"], state["buf"] = {}, None, None, None
        state["hbytes"] = 0
        state["parts"] += 1
        if state["parts"] > PART_LIMIT:
            raise BadUpload(f"a multipart body has at most {PART_LIMIT} parts")

    def _header_bytes(n: int) -> None:
        state["hbytes"] += n
        if state["hbytes"] > HEADER_LIMIT:
            raise BadUpload(f"a part's headers are at most {HEADER_LIMIT} bytes")

    def on_header_field(d, s, e):
        _header_bytes(e - s)
        state["hname"] += d[s:e]

    def on_header_value(d, s, e):
        _header_bytes(e - s)
        state["hval"] += d[s:e]

    def on_header_end():
        state["headers"][state["hname"].lower()] = state["hval"]
        state["hname"], state["hval"] = b"", b""

    def on_headers_finished():
        _, o = parse_options_header(state["headers"].get(b"content-disposition", b""))
        name = o.get(b"name", b"").decode("utf-8", "replace")
        state["name"] = name
        if name == "file" or b"filename" in o:
            if any(True for _ in sinks):
                raise BadUpload("send one file part only")
            state["sink"] = _Sink(tmp_dir)
            sinks.append(state["sink"])
        elif name in FIELD_LIMITS:
            if name in fields:
                raise BadUpload(f"form field {name!r} is given twice")
            state["buf"] = bytearray()
        else:
            raise BadUpload(f"unknown form field {name!r}: a job takes file, params and callback_url")

    def on_part_data(d, s, e):
        if state["sink"] is not None:
            state["sink"].write(d[s:e])
        else:
            state["buf"] += d[s:e]
            if len(state["buf"]) > FIELD_LIMITS[state["name"]]:
                raise BadUpload(f"form field {state['name']!r} is longer than {FIELD_LIMITS[state['name']]} bytes")

    def on_part_end():
        if state["sink"] is not None:
            state["sink"].close()
        elif state["buf"] is not None:
            fields[state["name"]] = bytes(state["buf"]).decode("utf-8", "replace")

    parser = MultipartParser(
        boundary,
        callbacks={
            "on_part_begin": on_part_begin, "on_header_field": on_header_field, "on_header_value": on_header_value,
            "on_header_end": on_header_end, "on_headers_finished": on_headers_finished,
            "on_part_data": on_part_data, "on_part_end": on_part_end,
        },
    )
    try:
        async for chunk in _counted(stream, limit, body_h):
            try:
                parser.write(chunk)
            except BadUpload:
                raise
            except Exception as exc:
                raise BadUpload(f"malformed multipart body: {exc}") from None
        parser.finalize()
    except BaseException:
        for sk in sinks:
            sk.close()
            if os.path.exists(sk.path):
                os.unlink(sk.path)
        raise
    if not sinks:
        return Upload(None, 0, "", body_h.hexdigest(), fields)
    sk = sinks[0]
    sk.close()
    return Upload(sk.path, sk.size, sk.h.hexdigest(), body_h.hexdigest(), fields)
