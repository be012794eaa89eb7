"""A network from its file, whichever kind: ``load_network(path)`` for every command that flies or evaluates one."""

from __future__ import annotations

from pathlib import Path

from agent.checkpoint import ModelMeta, load_model


def load_network(path: str | Path, threads: int = 1) -> tuple[object, ModelMeta]:
    """(network, ``ModelMeta``) of a model file: an ONNX export (``.onnx``, run by ONNX Runtime,
    ``agent.onnx_model``) or a torch model file (``.pt``); either computes on ``threads`` threads and answers
    ``q_values(obs)``. Raises ValueError naming the file if it is neither."""
    if Path(path).suffix.lower() == ".onnx":
        from agent.onnx_model import load_onnx

        return load_onnx(path, threads)
    try:
        import torch
    except ImportError:
        raise ValueError(f"{path}: a torch model needs PyTorch, which is not installed here; fly its ONNX export "
                         f"(python -m agent.export --model {path} --out NAME.onnx, then --model NAME.onnx)") from None

    torch.set_num_threads(threads)
    return load_model(path)
