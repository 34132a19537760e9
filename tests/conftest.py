"""Shared fixtures; helpers live in the ``helpers`` package (tests/ is on the path)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh


@pytest.fixture(scope="session")
def sphere():
    m = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    return np.asarray(m.vertices) + 0.5, np.asarray(m.faces, dtype=np.int64)
