"""Fixtures shared by the tests (the one place for them: tests import no helper module of their own; the library's
``sitl_bridge.ports.loopback_config`` gives a bridge config on free ports, the test tools tests and benches
share are in ``sitl_bridge.testing`` (the fuzzer, a ground station, ``serve`` as a process) and ``agent.testing``)."""

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = sorted((ROOT / "missions").glob("*.yaml"))

os.environ.setdefault("NUMBA_NUM_THREADS", "2")


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository's root (the shipped missions, models and examples are under it)."""
    return ROOT


@pytest.fixture(scope="session")
def mission_files() -> list[Path]:
    """The shipped missions, ``missions/*.yaml``, sorted."""
    return list(MISSIONS)


@pytest.fixture(params=MISSIONS, ids=lambda p: p.stem)
def mission_file(request) -> Path:
    """Each shipped mission in turn (the test runs once per mission file)."""
    return request.param


@pytest.fixture(scope="session")
def neighborhood():
    from sim.world_loader import load_world

    return load_world("neighborhood")
