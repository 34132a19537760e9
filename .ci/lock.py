"""Write requirements.lock: the exact versions of heightcut's runtime dependencies
(their closure, extras included) in the current environment, for the Docker image.

Usage: python .ci/lock.py > requirements.lock   (in a venv with `pip install .`)
"""

import importlib.metadata as md
import re

from packaging.requirements import Requirement


def closure(name: str, extras: tuple[str, ...] = (), seen: dict | None = None) -> dict:
    seen = {} if seen is None else seen
    key = re.sub(r"[-_.]+", "-", name).lower()
    if key in seen:
        return seen
    try:
        dist = md.distribution(name)
    except md.PackageNotFoundError:
        return seen
    seen[key] = dist.version
    for r in dist.requires or []:
        req = Requirement(r)
        if req.marker and not any(req.marker.evaluate({"extra": e}) for e in ("", *extras)):
            continue
        closure(req.name, tuple(req.extras), seen)
    return seen


if __name__ == "__main__":
    pins = closure("heightcut")
    pins.pop("heightcut", None)
    print("# Runtime dependencies of heightcut, pinned (Python 3.11, Linux x86_64): python .ci/lock.py")
    for k in sorted(pins):
        print(f"{k}=={pins[k]}")
