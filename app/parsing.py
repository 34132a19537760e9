"""Uploads parsed in a fresh process each, under a time and a memory limit.

A pool of long-lived parse processes hung when its recycling met concurrent
uploads, and a decompression bomb could drive a parser to gigabytes. Here
every parse runs in its own forkserver child with ``RLIMIT_AS`` set, the API
waits for it at most ``timeout_s`` and kills it after that, and at most
``concurrency`` parses run at once; a parser that dies, hangs or runs out of
memory is reported as such and the next upload gets a new one.
"""

from __future__ import annotations

import asyncio
import multiprocessing as mp
import resource
from dataclasses import dataclass
from multiprocessing import forkserver


class ParseFailed(Exception):
    """The parser did not answer: it timed out, ran out of memory or crashed."""


@dataclass(frozen=True)
class ParseLimits:
    """Limits of one parse.

    Attributes
    ----------
    timeout_s : float
        Seconds a parse may take.
    memory_bytes : int
        Address space of the parse process.
    concurrency : int
        Parses at once (others wait).
    """

    timeout_s: float = 120.0
    memory_bytes: int = 3 << 30
    concurrency: int = 2


def _child(conn, path: str, max_triangles: int, memory_bytes: int) -> None:  # pragma: no cover - in the child
    """Parse-process side: load and clean, send ("ok", summary) or (error class name, message)."""
    from app.forkserver_guard import die_with_parent

    die_with_parent()
    try:
        resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, memory_bytes))
    except (ValueError, OSError):
        pass
    try:
        from pipeline.meshio import load_mesh

        conn.send(("ok", load_mesh(path, max_triangles=max_triangles).summary()))
    except MemoryError:
        conn.send(("MemoryError", "the mesh needs more memory to parse than a parse may use"))
    except Exception as exc:  # the parent maps mesh errors to problems, anything else to a failed parse
        conn.send((type(exc).__name__, str(exc)))
    finally:
        conn.close()


class Parser:
    """Runs :func:`pipeline.meshio.load_mesh` on uploads, one process per parse."""

    def __init__(self, limits: ParseLimits = ParseLimits()):
        self.limits = limits
        self._sem: asyncio.Semaphore | None = None
        # children fork from a server that has imported the loader already (milliseconds, not a second);
        # the server is started here, from the creating thread, and dies with this process
        mp.get_context("forkserver").set_forkserver_preload(["pipeline.meshio", "app.forkserver_guard"])
        forkserver.ensure_running()

    async def parse(self, path: str, max_triangles: int) -> dict:
        """The cleaned mesh's summary.

        Raises
        ------
        pipeline.meshio.MeshError
            (and its subclasses) for a file that is not a usable mesh.
        ParseFailed
            The parser timed out, ran out of memory or died.
        """
        if self._sem is None:
            self._sem = asyncio.Semaphore(self.limits.concurrency)
        async with self._sem:
            return await asyncio.to_thread(self._run, path, max_triangles)

    def _run(self, path: str, max_triangles: int) -> dict:
        from pipeline import meshio

        ctx = mp.get_context("forkserver")
        recv, send = ctx.Pipe(duplex=False)
        proc = ctx.Process(target=_child, args=(send, path, max_triangles, self.limits.memory_bytes), daemon=True)
        proc.start()
        send.close()
        try:
            if not recv.poll(self.limits.timeout_s):
                raise ParseFailed(f"parsing took longer than {self.limits.timeout_s:g} s")
            try:
                kind, value = recv.recv()
            except EOFError:
                raise ParseFailed("the parser ran out of memory or crashed") from None
        finally:
            recv.close()
            if proc.is_alive():
                proc.kill()
            proc.join(5)
        if kind == "ok":
            return value
        if kind == "MemoryError":
            raise ParseFailed(value)
        errors = {"EmptyFile": meshio.EmptyFile, "UnknownFormat": meshio.UnknownFormat, "MeshError": meshio.MeshError}
        raise errors.get(kind, meshio.MeshError)(value)
