"""Export a model to ONNX: ``python -m agent.export --model models/generalist/last.pt --out generalist.onnx``.

The network goes through PyTorch's ONNX exporter (``torch.onnx.export(..., dynamo=True)``, opset ``OPSET`` unless
told), with a batch axis of any size; its ``ModelMeta`` (the ``TaskSpec`` a flight builds its observation from),
its run record (the ``summary.yaml`` beside the model) and the source file's SHA-256 go into the file's
metadata (``agent.onnx_model``). The file is written atomically, then read back with ONNX Runtime and checked
on probe observations against the torch network; the largest difference is printed.

Needs the ground-side extra (``pip install -e '.[export]'``: onnx, onnxscript, onnxruntime); a vehicle that
flies the file needs onnxruntime alone (README, "On the vehicle").
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import sys
import warnings
from pathlib import Path

import numpy as np
import yaml

from agent.checkpoint import atomic_write, load_model
from agent.onnx_model import FORMAT, INPUT_IMAGE, INPUT_SCALARS, OUTPUT_Q, load_onnx, scaled_difference
from sim.config import to_dict

OPSET = 18
"""The ONNX operator set written unless told (ONNX Runtime has run it since 1.14)."""
PARITY_TOLERANCE = 1e-5
"""The largest |Q_onnx - Q_torch| an export may have on the probe observations, of each one's Q scale
(max(1, max_a |Q|)): float32's rounding over the network's sums (docs/RESULTS.md, "On the vehicle")."""


def probe_observations(meta, n: int = 64, seed: int = 0) -> dict[str, np.ndarray]:
    """``n`` random observations of the model's shapes (an image in [0, 1], scalars in [-1, 1])."""
    rng = np.random.default_rng(seed)
    obs = {"image": rng.random((n, *meta.image_shape), dtype=np.float32)}
    if meta.n_scalars:
        obs["scalars"] = rng.uniform(-1.0, 1.0, (n, meta.n_scalars)).astype(np.float32)
    return obs


def metadata(model: Path, meta) -> dict[str, str]:
    """The file's ``doorstep.*`` metadata: the model's meta, its run record and where it came from."""
    summary = model.parent / "summary.yaml"
    try:
        run = yaml.safe_load(summary.read_text()) if summary.exists() else None
    except yaml.YAMLError as err:
        raise ValueError(f"{summary}: the run record beside the model is not YAML ({err})") from None
    return {"doorstep.format": FORMAT, "doorstep.meta": json.dumps(to_dict(meta)),
            "doorstep.run": json.dumps(run, default=str), "doorstep.source": str(model),
            "doorstep.source_sha256": hashlib.sha256(model.read_bytes()).hexdigest()}


def export_onnx(model: str | Path, out: str | Path, opset: int = OPSET) -> dict:
    """Write the torch model file ``model`` as ONNX to ``out``; returns what was written and the largest
    |Q_onnx - Q_torch| on probe observations. ValueError naming the file if ``model`` is not a model file."""
    import torch

    model, out = Path(model), Path(out)
    net, meta = load_model(model)
    probe = probe_observations(meta, 2)
    args = (torch.from_numpy(probe["image"]),) + ((torch.from_numpy(probe["scalars"]),) if meta.n_scalars else ())
    names = [INPUT_IMAGE, INPUT_SCALARS][:len(args)]
    batch = torch.export.Dim("batch", min=1)
    logging.getLogger("torch.onnx").setLevel(logging.ERROR)  # its notices of operators we do not use (torchvision)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the exporter's deprecation notices of torch internals, not ours to act on
        program = torch.onnx.export(net, args, dynamo=True, opset_version=opset, input_names=names,
                                    output_names=[OUTPUT_Q], dynamic_shapes=tuple({0: batch} for _ in args),
                                    verbose=False)
    program.model.metadata_props.update(metadata(model, meta))
    program.model.doc_string = f"Doorstep Q-network ({meta.task.state}, {meta.task.actions} actions) from {model}"
    atomic_write(out, lambda tmp: program.save(str(tmp)))
    onnx_net, _ = load_onnx(out)
    obs = probe_observations(meta)
    q_torch, q_onnx = net.q_values(obs), onnx_net.q_values(obs)
    return {"out": str(out), "opset": opset, "bytes": out.stat().st_size, "inputs": names,
            "max_abs_diff": float(np.abs(q_onnx - q_torch).max()),
            "max_normwise_diff": float(scaled_difference(q_onnx, q_torch).max()),
            "same_greedy": bool((q_onnx.argmax(1) == q_torch.argmax(1)).all())}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m agent.export", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", required=True, help="torch model file (.pt), e.g. models/generalist/last.pt")
    p.add_argument("--out", required=True, help="the ONNX file to write, e.g. generalist.onnx")
    p.add_argument("--opset", type=int, default=OPSET, help="ONNX operator set (default %(default)s)")
    args = p.parse_args(argv)
    if Path(args.out).suffix.lower() != ".onnx":
        print(f"agent.export: --out {args.out}: expected a file name ending .onnx (what the flights read as ONNX)",
              file=sys.stderr)
        return 2
    try:
        report = export_onnx(args.model, args.out, args.opset)
    except (ValueError, OSError) as err:
        print(f"agent.export: {err}", file=sys.stderr)
        return 2
    print(f"wrote {report['out']} ({report['bytes']:,} bytes, opset {report['opset']}, inputs "
          f"{', '.join(report['inputs'])}); on 64 probe observations |Q_onnx - Q_torch| <= "
          f"{report['max_abs_diff']:.2e}, greedy actions {'equal' if report['same_greedy'] else 'DIFFERENT'}")
    if not report["same_greedy"] or report["max_normwise_diff"] > PARITY_TOLERANCE:
        Path(report["out"]).unlink(missing_ok=True)
        print(f"agent.export: the export does not compute the network's Q-values (largest difference "
              f"{report['max_normwise_diff']:.1e} of the Q scale, tolerance {PARITY_TOLERANCE:g}): removed",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
