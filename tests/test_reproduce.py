"""agent.reproduce: the reduced protocol end to end, then again (everything is kept, nothing redone)."""

from __future__ import annotations

import dataclasses
import json
import shutil

import pytest
import yaml

from agent.reproduce import BEYOND_PAPER, NETS, QUICK, reproduce, train_job
from agent.train import flat_config, train_config
from sim.config import ConfigError

TINY = dataclasses.replace(QUICK, total_steps=400, episodes=2, learning_starts=100, epsilon_anneal_steps=300,
                           checkpoint_every=300)
"""Smaller than ``--quick`` (1,500 steps, 5 episodes): what is tested is the bookkeeping, not the figures."""


def test_a_reduced_protocol_writes_results_and_resumes(tmp_path):
    path = reproduce(tmp_path, TINY)
    text = path.read_text()
    for net in ("cnn", "jnn2d", "jnn3d"):
        for ck in ("best", "last"):
            for mission in ("D1", "D2", "D3"):
                result = json.loads((tmp_path / "runs" / f"{net}_s0" / f"eval_{ck}_{mission}.json").read_text())
                assert result["episodes"] == TINY.episodes
                assert f"| {net} | {ck} | {mission} | {100 * result['success_rate']:.0f} % |" in text
    assert "195.39 [196.69, 193.74], 100 %" in text  # the paper's JNN-2D on D1, beside ours
    assert (tmp_path / "learning_curves.png").stat().st_size > 10_000
    assert text.count("(paper: 40 h)") == 3
    held = {net: flat_config(train_config(yaml.safe_load((tmp_path / "runs" / f"{net}_s0"
                                                          / "config.yaml").read_text())))
            for net in NETS}
    assert {k: held["jnn3d"][k] for k in BEYOND_PAPER["jnn3d"]} == BEYOND_PAPER["jnn3d"]  # what is not the paper's
    assert held["jnn2d"]["observe_setpoint"] is False and held["jnn2d"]["n_step"] == 1 and "cnn" not in BEYOND_PAPER
    assert "Not in the paper: jnn3d learns with the body velocity setpoint in the state" in text

    # a run of another configuration beside the protocol gets its own table
    shutil.copytree(tmp_path / "runs" / "jnn3d_s0", tmp_path / "ablations" / "jnn3d_other_s0")
    # the hand-written discussion survives a rewrite; a second call finds every job done
    path.write_text(text + "\n## Discussion\n\nwritten by hand\n")
    stamps = {p: p.stat().st_mtime_ns for p in (tmp_path / "runs").rglob("*") if p.suffix in (".pt", ".json")}
    text = reproduce(tmp_path, TINY).read_text()
    assert stamps == {p: p.stat().st_mtime_ns for p in (tmp_path / "runs").rglob("*") if p.suffix in (".pt", ".json")}
    assert text.endswith("## Discussion\n\nwritten by hand\n") and text.count("## Discussion") == 1
    best_d1 = json.loads((tmp_path / "ablations" / "jnn3d_other_s0" / "eval_best_D1.json").read_text())
    assert (f"| `ablations/jnn3d_other_s0` | jnn3d, seed 0 | nothing | {100 * best_d1['success_rate']:.0f} % "
            f"({best_d1['mean_return']:.1f}) |") in text

    # a run folder whose config has a key TrainConfig does not know is refused, as a resume refuses it
    record = tmp_path / "runs" / "cnn_s0" / "config.yaml"
    record.write_text(record.read_text() + "learning_rat: 0.1\n")
    with pytest.raises(ConfigError, match=r"cnn_s0/config.yaml: learning_rat: unknown key"):
        train_job(str(tmp_path), "cnn", 0, TINY, progress=False)
    # a run folder made with another configuration is refused, naming the file and the field
    other = dataclasses.replace(TINY, total_steps=TINY.total_steps + 1)
    with pytest.raises(ConfigError, match=r"jnn2d_s0/config.yaml: total_steps: this run was made with 400"):
        train_job(str(tmp_path), "jnn2d", 0, other, progress=False)
