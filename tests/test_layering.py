"""The package layers: segment < deform < mold < pipeline < app, and no import cycles.

Every import counts, including those inside functions (where back edges
used to hide). ``from a.b import c`` is an edge to the module ``a.b.c`` when
that is a module, else to ``a.b``; the implicit import of a parent package
is not an edge.
"""

from __future__ import annotations

import ast
import os
import tomllib

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LAYERS = ("segment", "deform", "mold", "pipeline", "app")


def _modules() -> dict[str, str]:
    out = {}
    for pkg in LAYERS:
        for d, _dirs, files in os.walk(os.path.join(ROOT, pkg)):
            for f in files:
                if f.endswith(".py"):
                    rel = os.path.relpath(os.path.join(d, f), ROOT)[:-3].replace(os.sep, ".")
                    out[rel.removesuffix(".__init__")] = os.path.join(d, f)
    return out


def _resolve(name: str, modules: dict[str, str]) -> str | None:
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name or None


def import_graph() -> dict[str, set[str]]:
    """Module -> the project modules it imports (anywhere in its body)."""
    modules = _modules()
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for mod, path in modules.items():
        with open(path) as fh:
            tree = ast.parse(fh.read(), path)
        pkg = mod if path.endswith("__init__.py") else mod.rpartition(".")[0]
        for node in ast.walk(tree):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = pkg.split(".")
                    base = ".".join(parts[: len(parts) - node.level + 1] + ([base] if base else []))
                targets = [f"{base}.{a.name}" for a in node.names]
            for t in targets:
                r = _resolve(t, modules)
                if r is not None and r != mod:
                    graph[mod].add(r)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_graph_sees_function_level_imports():
    g = import_graph()
    # pipeline.meshio imports segment.geometry; the CLI imports the pipeline inside main()
    assert "segment.geometry" in g["pipeline.meshio"]
    assert "pipeline.run" in g["app.cli"]


def test_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_from_a_higher_layer():
    rank = {p: i for i, p in enumerate(LAYERS)}
    bad = [(m, t) for m, ts in import_graph().items() for t in ts
           if rank[t.split(".")[0]] > rank[m.split(".")[0]]]
    assert not bad, f"lower packages import higher ones: {bad}"


@pytest.mark.parametrize("layer", LAYERS)
def test_no_import_cycles(layer):
    cycles = [c for c in _cycles(import_graph()) if any(m.split(".")[0] == layer for m in c)]
    assert not cycles, f"import cycles: {cycles}"


def test_every_package_is_installed_and_shipped():
    """pyproject's package list and the Dockerfile's COPY lines name every layer
    (a package left out installs and tests fine from a checkout, then fails in the image)."""
    with open(os.path.join(ROOT, "pyproject.toml")) as fh:
        pyproject = fh.read()
    with open(os.path.join(ROOT, "Dockerfile")) as fh:
        dockerfile = fh.read()
    for pkg in LAYERS:
        assert f'"{pkg}*"' in pyproject, f"pyproject.toml does not install {pkg}"
        assert f"COPY {pkg} ./{pkg}" in dockerfile, f"the Dockerfile does not copy {pkg}"


def test_docker_image_is_pinned_and_layered():
    """Dependencies come from the lock file before the source is copied (a code change
    does not reinstall them); the base image and every core dependency are pinned;
    the compose worker, which serves no HTTP, has no HTTP healthcheck."""
    import re

    with open(os.path.join(ROOT, "Dockerfile")) as fh:
        docker = fh.read()
    assert re.search(r"^FROM python:\d+\.\d+\.\d+-slim-\w+$", docker, re.M)
    assert docker.index("COPY requirements.lock") < docker.index("RUN pip install -r requirements.lock") \
        < docker.index("COPY app ./app")
    assert "--no-deps" in docker and "heightcut run" in docker  # numba kernels compiled into the image
    with open(os.path.join(ROOT, "requirements.lock")) as fh:
        pins = {ln.split("==")[0] for ln in fh if "==" in ln}
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as fh:
        deps = tomllib.load(fh)["project"]["dependencies"]
    for dep in deps:
        name = re.split(r"[\[<>=!~ ]", dep, maxsplit=1)[0].lower().replace("_", "-")
        assert name in pins, f"{name} is not pinned in requirements.lock"
    with open(os.path.join(ROOT, "docker-compose.yml")) as fh:
        compose = fh.read()
    worker = compose[compose.index("  worker:"):]
    assert "healthcheck: {disable: true}" in worker.split("\n\n")[0]
