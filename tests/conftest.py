"""Shared test fixtures: small generated meshes and the optional shared data folder."""

from pathlib import Path

import numpy as np
import pytest

#: Real meshes beside the project (never committed); tests that read them skip without it.
SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def shared_data(*parts) -> Path:
    """Path under ../shared/data, or skip the test when that folder is absent."""
    path = SHARED_DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"shared data not available: {path}")
    return path


@pytest.fixture
def sphere():
    """Icosphere (subdivisions 3): V (642, 3) float64, F (1280, 3) int64."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=3)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)
