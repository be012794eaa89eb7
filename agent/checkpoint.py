"""Checkpoints, written atomically (temporary file, fsync, rename).

A model file (``best.pt``, ``last.pt``) holds the network weights and what is needed to rebuild it
and its environment: the state, the action set, the observation shapes, the mission it was trained
on and the training config. A resume file (``resume.pt`` + ``replay.npz``) holds everything else a
killed run needs to continue: target network, optimizer, replay memory, RNG states, counters.
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces

from agent.networks import QNetwork


def atomic_write(path: str | Path, write) -> Path:
    """Call ``write(tmp_path)`` then move the file into place, so readers never see a partial file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    write(tmp)
    with open(tmp, "rb+") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def save_model(path: str | Path, net: QNetwork, meta: dict[str, Any]) -> Path:
    payload = {"format": "doorstep-qnet-1", "state_dict": net.state_dict(), "meta": meta}
    return atomic_write(path, lambda tmp: torch.save(payload, tmp))


def observation_space_from_meta(meta: dict[str, Any]) -> spaces.Dict:
    obs = {"image": spaces.Box(0.0, 1.0, tuple(meta["image_shape"]), np.float32)}
    if meta.get("n_scalars"):
        obs["scalars"] = spaces.Box(-np.inf, np.inf, (meta["n_scalars"],), np.float32)
    return spaces.Dict(obs)


def env_options(meta: dict[str, Any]) -> dict[str, Any]:
    """The ``DeliveryVecEnv`` options a model was trained with (a model file predating one: its default)."""
    return {"state": meta["net"], "actions": meta["actions"], "frame_stack": meta.get("frame_stack", 1),
            "observe_setpoint": meta.get("observe_setpoint", False),
            "observe_bearing": meta.get("observe_bearing", False)}


def load_model(path: str | Path) -> tuple[QNetwork, dict[str, Any]]:
    """Rebuild a network from a model file; raises ValueError naming the file if it is not one."""
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except (OSError, RuntimeError, EOFError, pickle.UnpicklingError) as err:
        raise ValueError(f"{path}: cannot read the model ({err})") from None
    if not isinstance(payload, dict) or payload.get("format") != "doorstep-qnet-1":
        raise ValueError(f"{path}: not a Doorstep model file (expected format doorstep-qnet-1)")
    meta = payload.get("meta", {})
    try:
        net = QNetwork(observation_space_from_meta(meta), meta["n_actions"], dueling=meta.get("dueling", False))
        net.load_state_dict(payload["state_dict"])
    except KeyError as err:
        raise ValueError(f"{path}: the model file lacks {err}") from None
    except RuntimeError as err:
        raise ValueError(f"{path}: the weights do not fit the network its metadata describes ({err})") from None
    net.eval()
    return net, meta
