"""The example runs on the mesh that ships with pymeshlab and writes every output."""

import importlib.util
import json
from pathlib import Path

import numpy as np

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "segment_cow.py"


def test_segment_cow_example(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("segment_cow", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.main(["-o", str(tmp_path / "cow")]) == 0
    out = tmp_path / "cow"
    record = json.loads((out / "labels.json").read_text())
    assert list(record["labels"].values()) == ["head", "body", "legs", "tail"]
    assert sorted(p.name for p in (out / "parts").glob("*.ply")) == ["body.ply", "head.ply", "legs.ply", "tail.ply"]
    assert (out / "renders" / "segmentation.png").is_file()
    labels = np.load(out / "labels.npy")
    assert len(labels) == record["n_faces"] == 5804
    text = capsys.readouterr().out
    argmax_parts, cut_parts = [int(s) for s in text.split("connected parts: argmax ")[1].split("\n")[0].split(", graph cut ")]
    assert cut_parts < argmax_parts / 10
