"""The network exported to ONNX (agent.export) and flown by ONNX Runtime (agent.onnx_model): its metadata, its
parity with torch, flights without torch, and the files it refuses."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys

import numpy as np
import onnx
import pytest
import yaml

from agent import suite
from agent.checkpoint import load_model
from agent.evaluation import evaluate
from agent.export import main as export_main
from agent.flight.config import SHIPPED_MODEL
from agent.flight.delivery import fly
from agent.fly import main as fly_main
from agent.navigator import Navigation
from agent.network_file import load_network
from agent.onnx_model import FORMAT, OnnxQNetwork, scaled_difference
from agent.shield import CollisionPrevention
from agent.testing.no_torch import environ_without_torch
from agent.testing.recorded import RecordedNetwork
from sim.mission_loader import resolve_mission

SHIPPED_ONNX = SHIPPED_MODEL.with_suffix(".onnx")
CNN_MODEL = SHIPPED_MODEL.parents[1] / "cnn" / "best.pt"
"""A network with no scalars: the image is its only input."""


def assert_same_q(q_onnx: np.ndarray, q_torch: np.ndarray) -> None:
    """Within 1e-5 of each observation's Q scale (max(1, max_a |Q|)): float32's own rounding over the network's
    sums (docs/RESULTS.md, "On the vehicle"); the same greedy action, the first of equal values."""
    assert (scaled_difference(q_onnx, q_torch) <= 1e-5).all(), np.abs(q_onnx - q_torch).max()
    np.testing.assert_array_equal(q_onnx.argmax(axis=1), q_torch.argmax(axis=1))


def test_the_shipped_export_is_of_the_shipped_model_and_carries_its_task_and_run_record():
    net, meta = load_network(SHIPPED_ONNX)
    _, torch_meta = load_model(SHIPPED_MODEL)
    assert isinstance(net, OnnxQNetwork) and meta == torch_meta
    assert net.run_record == yaml.safe_load((SHIPPED_MODEL.parent / "summary.yaml").read_text())
    props = {p.key: p.value for p in onnx.load(SHIPPED_ONNX, load_external_data=False).metadata_props}
    assert props["doorstep.format"] == FORMAT
    assert props["doorstep.source_sha256"] == hashlib.sha256(SHIPPED_MODEL.read_bytes()).hexdigest()


def test_onnx_q_values_match_torch_on_observations_of_suite_episodes_and_the_episodes_end_alike():
    """Every observation the network was shown over 8 episodes of validation worlds (shield and navigator on), at
    batch 1 and batched; and the same episodes flown by either network end with the same steps and return."""
    torch_net, meta = load_network(SHIPPED_MODEL)
    onnx_net, _ = load_network(SHIPPED_ONNX)
    tasks = suite.suite_tasks(resolve_mission("missions/D1.yaml"), suite.parse_worlds("procedural:5000-5001", "t"),
                              4, 0, suite.DEFAULT_DISTANCE_M)
    recorder = RecordedNetwork(torch_net)
    flown = [evaluate(net, meta, tasks, seed=0, prevention=CollisionPrevention(), navigation=Navigation())
             for net in (recorder, onnx_net)]
    for key in ("outcome_per_episode", "steps_per_episode", "returns"):
        assert flown[0][key] == flown[1][key]
    obs = recorder.batch()
    assert len(obs["image"]) > 200
    assert_same_q(onnx_net.q_values(obs), torch_net.q_values(obs))
    one = [{k: v[i:i + 1] for k, v in obs.items()} for i in range(0, len(obs["image"]), 7)]
    assert_same_q(np.concatenate([onnx_net.q_values(o) for o in one]),
                  np.concatenate([torch_net.q_values(o) for o in one]))


def test_export_of_a_network_without_scalars(tmp_path, capsys):
    out = tmp_path / "cnn.onnx"
    assert export_main(["--model", str(CNN_MODEL), "--out", str(out)]) == 0
    assert "greedy actions equal" in capsys.readouterr().out
    net, meta = load_network(out)
    torch_net, torch_meta = load_model(CNN_MODEL)
    assert meta == torch_meta and meta.n_scalars == 0 and net.run_record is not None
    assert [i.name for i in net.session.get_inputs()] == ["image"]
    rng = np.random.default_rng(1)
    obs = {"image": rng.random((33, *meta.image_shape), dtype=np.float32)}  # a batch size it was not exported with
    assert_same_q(net.q_values(obs), torch_net.q_values(obs))


def test_export_refuses_what_is_not_a_model_and_a_name_that_is_not_onnx(tmp_path, capsys):
    (tmp_path / "junk.pt").write_bytes(b"not a model")
    assert export_main(["--model", str(tmp_path / "junk.pt"), "--out", str(tmp_path / "x.onnx")]) == 2
    assert "junk.pt: cannot read the model" in capsys.readouterr().err
    assert export_main(["--model", str(SHIPPED_MODEL), "--out", str(tmp_path / "x.pt")]) == 2
    assert "expected a file name ending .onnx" in capsys.readouterr().err
    assert not (tmp_path / "x.onnx").exists()


def rewritten(tmp_path, name: str, change) -> str:
    """The shipped export with ``change(metadata dict)`` applied to its doorstep.* metadata, saved as ``name``."""
    model = onnx.load(SHIPPED_ONNX)
    props = {p.key: p.value for p in model.metadata_props}
    change(props)
    del model.metadata_props[:]
    for key, value in props.items():
        model.metadata_props.add(key=key, value=value)
    path = tmp_path / name
    onnx.save(model, path)
    return str(path)


def with_meta(edit):
    def change(props):
        meta = json.loads(props["doorstep.meta"])
        edit(meta)
        props["doorstep.meta"] = json.dumps(meta)
    return change


def one_frame(meta):
    meta["task"]["frame_stack"] = 1
    meta["image_shape"] = [1, 20, 100]


@pytest.mark.parametrize("name, change, message", [
    ("plain.onnx", lambda props: props.clear(), "plain.onnx: not a Doorstep ONNX export (metadata doorstep.format"),
    ("nometa.onnx", lambda props: props.pop("doorstep.meta"), "nometa.onnx: metadata doorstep.meta is missing"),
    ("badjson.onnx", lambda props: props.update({"doorstep.meta": "{"}), "badjson.onnx: metadata doorstep.meta or"),
    ("stack1.onnx", with_meta(one_frame), "stack1.onnx: input 'image' is tensor(float) ['batch', 4, 20, 100]; its "
                                          "metadata needs tensor(float) [batch, 1, 20, 100]"),
    ("shape.onnx", with_meta(lambda m: m.update(image_shape=[4, 30, 100])),
     "shape.onnx: metadata doorstep.meta: image_shape: image_shape must be (4, 20, 100)"),
    ("actions.onnx", with_meta(lambda m: m["task"].update(actions="vertical")),
     "actions.onnx: metadata doorstep.meta: n_actions: n_actions must be 6"),
    ("state.onnx", with_meta(lambda m: m["task"].update(state="jnn9")), "state.onnx: metadata doorstep.meta: "),
])
def test_a_file_without_our_metadata_or_not_matching_it_is_refused_before_take_off(tmp_path, capsys, name, change,
                                                                                   message):
    path = rewritten(tmp_path, name, change)
    with pytest.raises(ValueError) as err:
        load_network(path)
    assert message in str(err.value)
    assert fly_main(["--mission", "missions/D1.yaml", "--model", path, "--out", str(tmp_path / "fly")]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "fly").exists()  # refused before any bridge, link or record


def test_an_unreadable_onnx_file_is_refused(tmp_path):
    (tmp_path / "junk.onnx").write_bytes(b"\x00not a protobuf")
    with pytest.raises(ValueError, match="junk.onnx: cannot read the ONNX model"):
        load_network(tmp_path / "junk.onnx")
    with pytest.raises(ValueError, match="missing.onnx: cannot read the ONNX model"):
        load_network(tmp_path / "missing.onnx")


def strip_timing(path) -> list[dict]:
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    return [{k: v for k, v in row.items() if k not in ("wall_s", "decision_ms")} for row in rows]


def test_the_same_flight_over_mavlink_in_lockstep_with_either_model(tmp_path):
    """D1 against the embedded bridge (lockstep, the same seed): every record of the flight log -- each state, action
    and setpoint -- the same with the torch network and its ONNX export."""
    results = {}
    for model in (SHIPPED_MODEL, SHIPPED_ONNX):
        results[model.suffix] = fly("missions/D1.yaml", model=model, out=tmp_path / model.suffix[1:], seed=3,
                                    log=lambda text: None, plot=False)
    assert results[".pt"].outcome == results[".onnx"].outcome == "success"
    assert results[".pt"].steps == results[".onnx"].steps
    flown = [strip_timing(tmp_path / kind / "flight.jsonl") for kind in ("pt", "onnx")]
    assert len(flown[0]) > 100 and flown[0] == flown[1]


#: third-party top-level modules a companion flight may import (requirements/companion.txt; numba brings llvmlite,
#: gymnasium its farama_notifications, cloudpickle and typing_extensions, pymavlink fastcrc, pyserial serial)
COMPANION_MODULES = {"numpy", "numba", "llvmlite", "gymnasium", "farama_notifications", "cloudpickle",
                     "typing_extensions", "yaml", "pymavlink", "fastcrc", "onnxruntime", "serial"}

FLY_AND_LIST_MODULES = """
import json, runpy, sys
sys.argv = ["agent.fly"] + sys.argv[1:]
try:
    runpy.run_module("agent.fly", run_name="__main__")
except SystemExit as end:
    code = end.code
ours = ("agent", "sim", "sitl_bridge", "__editable__", "_distutils_hack", "_cython", "cython_runtime", "__main__",
        "__mp_main__")
print("MODULES", json.dumps(sorted({m.split(".")[0] for m in sys.modules} - set(sys.stdlib_module_names)
                        - {m for m in sys.modules if m.startswith(ours)})))
sys.exit(code)
"""


def test_agent_fly_delivers_d1_with_the_onnx_model_where_torch_cannot_be_imported(tmp_path, repo_root):
    env = environ_without_torch(tmp_path / "blocker")
    assert subprocess.run([sys.executable, "-c", "import torch"], env=env, capture_output=True).returncode != 0
    out = tmp_path / "fly"
    done = subprocess.run([sys.executable, "-c", FLY_AND_LIST_MODULES, "--mission", "missions/D1.yaml", "--model",
                           str(SHIPPED_ONNX), "--out", str(out), "--no-plot"], env=env, cwd=repo_root,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "D1: success" in done.stdout
    assert json.loads((out / "result.json").read_text())["outcome"] == "success"
    modules = set(json.loads(done.stdout.split("MODULES ", 1)[1].splitlines()[0]))
    assert "onnxruntime" in modules and not modules - COMPANION_MODULES, modules - COMPANION_MODULES


def test_the_companion_requirements_are_the_projects_own_and_name_no_torch(repo_root):
    from packaging.requirements import Requirement
    tomllib = pytest.importorskip("tomllib")
    project = {Requirement(r).name for r in tomllib.loads(
        (repo_root / "pyproject.toml").read_text())["project"]["dependencies"]}
    lines = [line.split("#")[0].strip() for line in (repo_root / "requirements" / "companion.txt").read_text()
             .splitlines()]
    companion = {Requirement(line).name for line in lines if line}
    assert "torch" not in companion and "onnxruntime" in companion
    assert companion - {"onnxruntime", "pyserial"} <= project  # the runtime, and pymavlink's serial links


def test_agent_evaluate_runs_the_export_and_writes_beside_the_torch_models_results(tmp_path, capsys):
    from agent.evaluate import main as evaluate_main
    for model in (SHIPPED_MODEL, SHIPPED_ONNX):
        assert evaluate_main(["--model", str(model), "--mission", "missions/D2.yaml", "--episodes", "3",
                              "--out", str(tmp_path)]) == 0
    torch_run, onnx_run = (json.loads((tmp_path / f"eval_last_D2{s}.json").read_text()) for s in ("", "_onnx"))
    for key in ("outcome_per_episode", "steps_per_episode", "returns"):
        assert torch_run[key] == onnx_run[key]


def test_a_torch_model_where_torch_is_not_installed_is_refused_naming_the_export(tmp_path, repo_root):
    env = environ_without_torch(tmp_path / "blocker")
    done = subprocess.run([sys.executable, "-m", "agent.fly", "--mission", "missions/D1.yaml", "--out",
                           str(tmp_path / "fly")], env=env, cwd=repo_root, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr[-2000:]
    assert "last.pt: a torch model needs PyTorch" in done.stderr and "agent.export" in done.stderr
    assert not (tmp_path / "fly").exists()
