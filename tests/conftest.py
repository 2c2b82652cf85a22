"""Shared test fixtures: small generated meshes and the optional shared data folder."""

import contextlib
import sys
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


@contextlib.contextmanager
def torch_threads_kept():
    """Put torch's process-wide thread count back on leaving (if torch was imported on entering).

    A run sets the count from its config (``--threads 1``), and CPU results differ between counts,
    so without this a fixture's fit would depend on which tests ran before it.
    """
    torch = sys.modules.get("torch")  # (not imported here: a test may check what it imports)
    threads = torch.get_num_threads() if torch is not None else None
    try:
        yield
    finally:
        if threads is not None and torch.get_num_threads() != threads:
            torch.set_num_threads(threads)


@pytest.fixture(autouse=True)
def torch_threads_restored():
    """Every test leaves torch's thread count as it found it (module fixtures use :func:`torch_threads_kept`)."""
    with torch_threads_kept():
        yield


@pytest.fixture
def sphere():
    """Icosphere (subdivisions 3): V (642, 3) float64, F (1280, 3) int64."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=3)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


# -- the device the device-parametrised tests run on ---------------------------------------------

def pytest_addoption(parser):
    parser.addoption("--device", default=None,
                     help="torch device of the tests that take the `device` fixture (default: $HL_TEST_DEVICE, "
                          "else cpu); e.g. --device cuda on a machine with a GPU")


def _test_device_name(config) -> str:
    import os

    return config.getoption("--device") or os.environ.get("HL_TEST_DEVICE") or "cpu"


def pytest_collection_modifyitems(config, items):
    """Mark every test that takes the ``device`` fixture, so ``-m device`` selects them (benchmarks/gpu_check.sh)."""
    for item in items:
        if "device" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.device)


@pytest.fixture(scope="session")
def device(pytestconfig):
    """The torch device under test: ``--device`` / ``$HL_TEST_DEVICE`` (cpu by default); skips only where CUDA is absent."""
    import torch

    name = _test_device_name(pytestconfig)
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        pytest.skip(f"--device {name}: CUDA is absent on this machine")
    if dev.type not in ("cpu", "cuda"):
        raise pytest.UsageError(f"--device {name}: only cpu and cuda are supported")
    return dev
