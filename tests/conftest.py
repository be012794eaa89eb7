import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = sorted((ROOT / "missions").glob("*.yaml"))

os.environ.setdefault("NUMBA_NUM_THREADS", "2")


@pytest.fixture(scope="session")
def neighborhood():
    from sim.world import load_world

    return load_world("neighborhood")
