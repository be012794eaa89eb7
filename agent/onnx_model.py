"""A network exported to ONNX, run by ONNX Runtime: what a flight needs on the vehicle, without torch.

The file (``agent.export`` writes it) holds the network's graph with two inputs, ``image`` (B, C, H, W) float32 in
[0, 1] and ``scalars`` (B, S) float32 (absent for a network without them), and one output ``q`` (B, A); and in its
metadata (ONNX ``metadata_props``, read back with ONNX Runtime's ``custom_metadata_map``):

- ``doorstep.format``: ``FORMAT``;
- ``doorstep.meta``: the model's ``agent.checkpoint.ModelMeta`` as JSON (its ``TaskSpec``: what the flight
  observes and does; the mission it was trained on; its training config);
- ``doorstep.run``: the run record beside the source model (its ``summary.yaml``) as JSON, or ``null``;
- ``doorstep.source`` and ``doorstep.source_sha256``: the torch model file it was exported from.

A file without them, or whose graph's inputs and outputs do not match its own metadata, is refused with an error
naming the file, and so is one whose metadata's shapes are not what its task builds from the depth band every
flight renders (``agent.checkpoint.ModelMeta.check_shapes``): before any link is opened. Nothing here imports
torch; ``onnxruntime`` is imported when a file is loaded.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agent.checkpoint import ModelMeta
from agent.replay import quantize
from sim.config import ConfigError

FORMAT = "doorstep-qnet-onnx-1"
"""``doorstep.format`` of a file this project exported."""
INPUT_IMAGE, INPUT_SCALARS, OUTPUT_Q = "image", "scalars", "q"


@dataclass
class OnnxQNetwork:
    """Q(s, .) of an exported network through an ONNX Runtime session (``agent.policy``'s interface)."""

    session: Any
    meta: ModelMeta
    path: Path
    run_record: dict | None = None
    """The training run's ``summary.yaml`` carried in the file (None if it had none)."""

    def q_values(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Q(s, .) for a batch of environment observations: (N, A) float32. The image goes through the memory's
        uint8 quantisation, as ``agent.networks.QNetwork.q_values`` (the same float32 values reach either)."""
        feed = {INPUT_IMAGE: quantize(obs["image"]).astype(np.float32) / np.float32(255.0)}
        if self.meta.n_scalars:
            feed[INPUT_SCALARS] = np.ascontiguousarray(obs["scalars"], dtype=np.float32)
        return self.session.run([OUTPUT_Q], feed)[0]


def scaled_difference(q: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """|q - reference| (N, A) over each observation's Q scale, max(1, max_a |reference|): what float32's rounding
    over a network's sums moves, whatever the Q-values' magnitude (the parity the export and its tests hold)."""
    return np.abs(q - reference) / np.maximum(1.0, np.abs(reference).max(axis=1, keepdims=True))


def read_metadata(path: Path, custom: dict[str, str]) -> tuple[ModelMeta, dict | None]:
    """``ModelMeta`` and run record from a file's custom metadata; ValueError naming the file and the key."""
    if custom.get("doorstep.format") != FORMAT:
        found = custom.get("doorstep.format")
        raise ValueError(f"{path}: not a Doorstep ONNX export (metadata doorstep.format: expected {FORMAT!r}, found "
                         f"{'nothing' if found is None else repr(found)}); export a model with python -m agent.export")
    try:
        saved = json.loads(custom["doorstep.meta"])
        run = json.loads(custom.get("doorstep.run", "null"))
    except KeyError:
        raise ValueError(f"{path}: metadata doorstep.meta is missing (the model's task and shapes)") from None
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: metadata doorstep.meta or doorstep.run is not JSON ({err})") from None
    try:
        return ModelMeta.from_saved(saved, f"{path}: metadata doorstep.meta"), run
    except ConfigError as err:
        raise ValueError(str(err)) from None


def check_graph(path: Path, session, meta: ModelMeta) -> None:
    """The graph's inputs and output are those ``meta`` describes (names, element type, shapes but the batch)."""
    expected = {INPUT_IMAGE: list(meta.image_shape)}
    if meta.n_scalars:
        expected[INPUT_SCALARS] = [meta.n_scalars]
    found = {i.name: i for i in session.get_inputs()}
    if set(found) != set(expected):
        raise ValueError(f"{path}: the graph's inputs are {sorted(found)}; its metadata (state {meta.task.state!r}) "
                         f"needs {sorted(expected)}")
    for name, shape in expected.items():
        i = found[name]
        if i.type != "tensor(float)" or list(i.shape[1:]) != shape:
            raise ValueError(f"{path}: input {name!r} is {i.type} {i.shape}; its metadata needs tensor(float) "
                             f"[batch, {', '.join(map(str, shape))}]")
    outputs = {o.name: o for o in session.get_outputs()}
    q = outputs.get(OUTPUT_Q)
    if q is None or q.shape[1:] != [meta.n_actions]:
        raise ValueError(f"{path}: the graph's output {OUTPUT_Q!r} must be [batch, {meta.n_actions}] (the task's "
                         f"actions); found {[(o.name, o.shape) for o in outputs.values()]}")


def load_onnx(path: str | Path, threads: int = 1) -> tuple[OnnxQNetwork, ModelMeta]:
    """(network, ``ModelMeta``) of an exported file, its session on ``threads`` threads (intra-op; one inter-op).
    Raises ValueError naming the file if it cannot be read, is not ours or does not match its metadata."""
    path = Path(path)
    try:
        import onnxruntime as ort
    except ImportError:
        raise ValueError(f"{path}: an ONNX model needs ONNX Runtime, which is not installed here (pip install "
                         f"onnxruntime, or requirements/companion.txt)") from None
    options = ort.SessionOptions()
    options.intra_op_num_threads, options.inter_op_num_threads = threads, 1
    try:
        session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    except Exception as err:  # onnxruntime raises its own exception types (Fail, InvalidProtobuf, NoSuchFile, ...)
        raise ValueError(f"{path}: cannot read the ONNX model ({err})") from None
    meta, run = read_metadata(path, session.get_modelmeta().custom_metadata_map)
    check_graph(path, session, meta)
    return OnnxQNetwork(session, meta, path, run), meta
