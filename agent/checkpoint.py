"""Checkpoints, written atomically (temporary file, fsync, rename).

A model file (``best.pt``, ``last.pt``) holds the network weights and its ``ModelMeta``: what is needed
to rebuild the network and its task (``sim.task.TaskSpec``: the state, the action set, the frame stack,
the observation options), the mission it was trained on and the training config. A resume file
(``resume.pt`` + the ``replay-STEP.npz`` it names) holds
everything else a killed run needs to continue: target network, optimizer, replay memory, RNG states,
counters, the episode log and the environment mid-episode (``agent.train._save_resume``).

A network exported to ONNX (``agent.export``) carries the same ``ModelMeta`` in its metadata
(``agent.onnx_model``); ``agent.network_file.load_network`` reads either kind of file. Nothing here imports torch
until a ``.pt`` file is read or written, so a flight of an ONNX model runs without it.
"""

from __future__ import annotations

import os
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from sim.camera import CameraModel
from sim.config import ConfigError, from_dict, to_dict
from sim.task import TaskSpec, nest_task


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


@dataclass(frozen=True)
class ModelMeta:
    """What a model file says of its network, saved beside the weights as plain data."""

    task: TaskSpec
    """What the network observes and does; an environment or a flight for it is built from this."""
    n_actions: int
    image_shape: tuple[int, ...]
    """(frame_stack, height, width) of the observation's image."""
    n_scalars: int
    mission: str = ""
    """The name of the mission it was trained on."""
    dueling: bool = False
    config: Any = None
    """The training config (``agent.train.TrainConfig`` as saved in the run's ``config.yaml``)."""
    parameters: int = 0
    step: int = 0
    """The training step the weights are from."""
    episode_return: float | None = None
    """``best.pt``: the training episode's return that made it the best so far."""
    success_rate: float | None = None
    """``best.pt`` of a run over a task pool: the share of successes in the last 100 training episodes that made
    it the best so far (returns of different tasks do not compare)."""

    def observation_space(self) -> spaces.Dict:
        obs = {"image": spaces.Box(0.0, 1.0, tuple(self.image_shape), np.float32)}
        if self.n_scalars:
            obs["scalars"] = spaces.Box(-np.inf, np.inf, (self.n_scalars,), np.float32)
        return spaces.Dict(obs)

    @classmethod
    def from_saved(cls, saved: dict[str, Any], source: str = "") -> ModelMeta:
        """From a model file's metadata; a file from before the task spec (flat ``net``, ``actions``, ...
        keys) is read with the defaults it had then. Raises ``ConfigError`` naming ``source``, and where the
        shapes it gives are not those its task observes and does with the flight's camera (``check_shapes``)."""
        try:
            meta = from_dict(cls, nest_task(saved))
        except ConfigError as err:
            raise ConfigError(err.field, err.reason, source) from None
        meta.check_shapes(source)
        return meta

    def check_shapes(self, source: str = "") -> None:
        """``image_shape``, ``n_scalars`` and ``n_actions`` are what ``task`` builds from the depth camera every
        flight and environment renders (``sim.camera.CameraModel``'s band); ``ConfigError`` naming the field."""
        camera = CameraModel()
        wanted = {"image_shape": self.task.image_shape(camera.band_rows, camera.width),
                  "n_scalars": self.task.n_scalars, "n_actions": self.task.n_actions}
        for name, value in wanted.items():
            found = getattr(self, name)
            if (tuple(found) if name == "image_shape" else found) != value:
                raise ConfigError(name, f"{name} must be {value} for the task (state {self.task.state!r}, "
                                        f"{self.task.actions} actions, frame_stack {self.task.frame_stack}) with a "
                                        f"{camera.band_rows}x{camera.width} depth band; got {found!r}", source)


def save_model(path: str | Path, net, meta: ModelMeta) -> Path:
    """Write ``net`` (an ``agent.networks.QNetwork``) and ``meta`` to the model file ``path``, atomically."""
    import torch

    payload = {"format": "doorstep-qnet-1", "state_dict": net.state_dict(), "meta": to_dict(meta)}
    return atomic_write(path, lambda tmp: torch.save(payload, tmp))


def load_model(path: str | Path):
    """Rebuild a network (``agent.networks.QNetwork``) and its ``ModelMeta`` from a torch model file; raises
    ValueError naming the file if it is not one."""
    import torch

    from agent.networks import QNetwork

    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except (OSError, RuntimeError, EOFError, pickle.UnpicklingError) as err:
        raise ValueError(f"{path}: cannot read the model ({err})") from None
    if not isinstance(payload, dict) or payload.get("format") != "doorstep-qnet-1":
        raise ValueError(f"{path}: not a Doorstep model file (expected format doorstep-qnet-1)")
    try:
        meta = ModelMeta.from_saved(payload.get("meta", {}), f"{path}: meta")
    except KeyError as err:
        raise ValueError(f"{path}: the model file lacks {err}") from None
    except ConfigError as err:
        raise ValueError(str(err)) from None
    try:
        net = QNetwork(meta.observation_space(), meta.n_actions, dueling=meta.dueling)
        net.load_state_dict(payload["state_dict"])
    except KeyError as err:
        raise ValueError(f"{path}: the model file lacks {err}") from None
    except RuntimeError as err:
        raise ValueError(f"{path}: the weights do not fit the network its metadata describes ({err})") from None
    net.eval()
    return net, meta
