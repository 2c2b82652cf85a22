"""Does the same seed give the same bits, and what do deterministic kernels cost?

Runs a short highlight (a generated bumpy sphere, CLIP with random weights) several times with
one seed, in three modes, each in a fresh process:

* ``default``: what ``hl highlight`` does (on CPU the loop turns deterministic kernels on; on CUDA
  it leaves torch's defaults, where index backward and ``grid_sample`` backward add atomically);
* ``deterministic``: ``torch.use_deterministic_algorithms(True)`` for the whole run (with
  ``CUBLAS_WORKSPACE_CONFIG=:4096:8``): an operation without a deterministic kernel raises,
  and the table names it;
* ``deterministic (warn only)``: the same with ``warn_only=True``, which runs such an
  operation anyway (with a warning).

Prints per mode: whether the runs' probabilities are bit-identical, the largest difference,
the median seconds per iteration, and its ratio to ``default``.

    python benchmarks/bench_determinism.py --device cuda                # 30 iterations, ViT-B/32
    python benchmarks/bench_determinism.py --device cpu --clip hl-tiny:random --iterations 2 --faces 2000
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from common import bumpy_sphere, print_table  # noqa: E402

MODES = ("default", "deterministic", "deterministic (warn only)")


def child(args) -> dict:
    import logging
    import warnings

    import numpy as np
    import torch

    import hl

    logging.getLogger("hl").setLevel(logging.ERROR)
    if args.mode != "default":
        torch.use_deterministic_algorithms(True, warn_only=args.mode.endswith("(warn only)"))
    V, F = bumpy_sphere(args.faces)
    config = hl.preset("paper", object="sphere", region="bump", clip=args.clip, device=args.device,
                       precision=args.precision)
    config.views.primary_view, config.views.bank_size = (0.0, 0.0), args.bank_size
    config.optim.iterations, config.optim.seed = args.iterations, 0
    runs, seconds, warned = [], [], set()
    try:
        for _ in range(args.runs):
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                result = hl.highlight((V, F), config=config, progress=False)
            warned |= {str(w.message).split(".")[0][:90] for w in caught if "determinis" in str(w.message)}
            runs.append(result.probabilities)
            times = [r["seconds"] for r in result.history]
            seconds += times[1:] or times  # the first iteration warms up
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[0]
        return {"mode": args.mode, "bit-identical": "raises", "max |Δp|": "-", "s/it": "-",
                "note": first[:160]}
    diff = max(float(np.abs(r - runs[0]).max()) for r in runs[1:])
    return {"mode": args.mode, "bit-identical": all(np.array_equal(r, runs[0]) for r in runs[1:]),
            "max |Δp|": diff, "s/it": statistics.median(seconds), "note": "; ".join(sorted(warned))[:160] or "-"}


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--clip", default="ViT-B-32:random")
    parser.add_argument("--precision", default="auto", choices=["auto", "fp32", "bf16", "fp16"])
    parser.add_argument("--faces", type=int, default=5000)
    parser.add_argument("--iterations", type=int, default=30)
    parser.add_argument("--runs", type=int, default=2, help="same-seed runs per mode (at least 2)")
    parser.add_argument("--bank-size", type=int, default=32)
    parser.add_argument("--modes", nargs="+", default=list(MODES), choices=MODES)
    parser.add_argument("--json", type=Path, default=None, help="also write the rows to this file")
    parser.add_argument("--mode", help=argparse.SUPPRESS)  # internal: one mode in this process
    args = parser.parse_args()
    args.runs = max(2, args.runs)
    if args.mode:
        print("RESULT " + json.dumps(child(args)))
        return
    rows = []
    for mode in args.modes:
        env = dict(os.environ)
        if mode != "default":
            env["CUBLAS_WORKSPACE_CONFIG"] = ":4096:8"  # what cuBLAS needs to be deterministic
        command = [sys.executable, __file__, "--mode", mode, "--device", args.device, "--clip", args.clip,
                   "--precision", args.precision, "--faces", str(args.faces), "--iterations", str(args.iterations),
                   "--runs", str(args.runs), "--bank-size", str(args.bank_size)]
        out = subprocess.run(command, env=env, capture_output=True, text=True)
        line = [ln for ln in out.stdout.splitlines() if ln.startswith("RESULT ")]
        if out.returncode or not line:
            tail = (out.stderr or out.stdout).strip().splitlines()
            rows.append({"mode": mode, "bit-identical": "failed", "max |Δp|": "-", "s/it": "-",
                         "note": (tail[-1] if tail else f"exit {out.returncode}")[:160]})
        else:
            rows.append(json.loads(line[0][7:]))
    base = rows[0]["s/it"] if isinstance(rows[0]["s/it"], float) else None
    for row in rows:
        row["vs default"] = row["s/it"] / base if base and isinstance(row["s/it"], float) else "-"
    print_table(rows, f"Same seed, {args.runs} runs of {args.iterations} iterations per mode ({args.clip}, "
                      f"{args.faces} faces, device {args.device}, precision {args.precision})")
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
