"""Optional dependencies (the ``pyproject.toml`` extras), imported when a feature needs them.

The main paths (training, evaluation, ``agent.fly``, ``sitl_bridge serve`` with the reduced
dynamics) need none of these; a feature that does imports its dependency through ``require``, which
names the extra to install when it is missing:

    jsbsim = require("jsbsim", extra="jsbsim", feature="--dynamics jsbsim")
"""

from __future__ import annotations

import importlib
from types import ModuleType

PACKAGES = {"jsbsim": "JSBSim", "mavsdk": "MAVSDK"}
"""Display names of the optional packages, for the error message."""


def require(module: str, extra: str, feature: str | None = None) -> ModuleType:
    """Import ``module``, or raise ImportError saying which extra installs it (and what ``feature`` needs it)."""
    try:
        return importlib.import_module(module)
    except ImportError as e:
        name = PACKAGES.get(module.split(".")[0], module)
        who = f"{feature} needs {name}" if feature else f"{name} ({module}) is not installed"
        raise ImportError(f"{who}: pip install -e '.[{extra}]'", name=module) from e
