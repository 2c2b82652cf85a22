"""The floor that ``benchmarks/bench_overhead.py`` prints under the field: its matrix products' operations.

``field_product_flops`` counts by the layer shapes; torch's own flop counter, run on a real
forward and backward of the field, must count the same (a wrong factor for the backward, or a
first layer that passes a gradient to the positions, would show as a mismatch).
"""

import importlib.util
import sys
from pathlib import Path

import pytest
import torch
from torch.utils.flop_counter import FlopCounterMode

from hl.field import FieldMLP

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_overhead.py"


@pytest.fixture(scope="module")
def bench():
    sys.path.insert(0, str(BENCH.parent))  # the script imports its sibling common.py
    try:
        spec = importlib.util.spec_from_file_location("bench_overhead", BENCH)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(BENCH.parent))
    return module


@pytest.mark.parametrize("width, depth, n_points", [(256, 4, 1706), (32, 2, 50)])
def test_field_product_flops_match_torchs_count_of_a_forward_and_backward(bench, width, depth, n_points):
    mlp = FieldMLP(width, depth)
    points = torch.rand(n_points, 3)  # positions need no gradient, as in an iteration
    with FlopCounterMode(display=False) as counter:
        mlp(points).sum().backward()
    assert bench.field_product_flops(mlp, n_points) == counter.get_total_flops()
