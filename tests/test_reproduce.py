"""agent.reproduce: the reduced protocol end to end, then again (everything is kept, nothing redone)."""

from __future__ import annotations

import json

from agent.reproduce import QUICK, reproduce


def test_quick_protocol_writes_results_and_resumes(tmp_path):
    path = reproduce(tmp_path, QUICK)
    text = path.read_text()
    for net in ("cnn", "jnn2d", "jnn3d"):
        for ck in ("best", "last"):
            for mission in ("D1", "D2", "D3"):
                result = json.loads((tmp_path / "runs" / f"{net}_s0" / f"eval_{ck}_{mission}.json").read_text())
                assert result["episodes"] == QUICK.episodes
                assert f"| {net} | {ck} | {mission} | {100 * result['success_rate']:.0f} % |" in text
    assert "195.39 [196.69, 193.74], 100 %" in text  # the paper's JNN-2D on D1, beside ours
    assert (tmp_path / "learning_curves.png").stat().st_size > 10_000
    assert text.count("(paper: 40 h)") == 3
    stamps = {p: p.stat().st_mtime_ns for p in (tmp_path / "runs").rglob("*") if p.suffix in (".pt", ".json")}
    reproduce(tmp_path, QUICK)  # a second call finds every job done
    assert stamps == {p: p.stat().st_mtime_ns for p in (tmp_path / "runs").rglob("*") if p.suffix in (".pt", ".json")}
