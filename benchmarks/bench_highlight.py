"""Cost of one highlight iteration against a bare CLIP forward+backward.

For generated meshes of about 5k, 50k, 250k and 1M faces (bumpy spheres),
with ``ViT-B-32:random`` and 5 views, per CLIP precision (fp32 and what
``auto`` picks here), prints: bare CLIP forward+backward on the batch in the
same precision; a full iteration and its parts; the ratio iteration / bare
CLIP; setup (rasterising the view bank); primary-view search and its share
of a 2500-iteration run; the time to a result of 2500 iterations (setup +
primary view + 2500 median iterations); peak memory (each row runs in a
fresh process).

    python benchmarks/bench_highlight.py                 # all sizes, fp32 and auto's precision
    python benchmarks/bench_highlight.py --sizes 5000 --repeats 5 --precisions fp32 bf16
    python benchmarks/bench_highlight.py --sizes 5000 --repeats 3 --clip ViT-L-14:random
    python benchmarks/bench_highlight.py --field-budget exact   # the official code's every-vertex mode
    python benchmarks/bench_highlight.py --device cuda --clip ViT-L-14:random --precisions fp32 fp16 bf16
    python benchmarks/bench_highlight.py --sizes 5000 --clip hl-tiny:random   # the overhead alone, CLIP ~free

Iterations are timed inside the loop's own context (:func:`hl.loop.deterministic`: on CPU,
deterministic kernels), so they cost what an iteration of ``hl highlight`` costs. "overhead" is
the median of the paired differences iteration - bare CLIP: everything an iteration does besides
CLIP. ``--bank-size`` rasterises fewer views (the time of an iteration does not depend on it;
setup does); ``--json`` also writes the rows to a file.
"""

from __future__ import annotations

import argparse
import json
import statistics
import resource
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from common import bumpy_sphere, paired_times, print_table  # noqa: E402

#: Untimed pairs before the timed ones (``--warmup``).
WARMUP = 2


def measure(n_faces: int, clip_spec: str, repeats: int, device: str, budget, precisions: list[str],
            bank_size: int | None = None, warmup: int = WARMUP) -> list[dict]:
    """One row per precision; all of them share one setup (mesh, CLIP, view bank) in this process."""
    import torch

    import hl

    V, F = bumpy_sphere(n_faces)
    config = hl.preset("paper", object="sphere", region="bump", clip=clip_spec, device=device,
                       precision=precisions[0])
    config.optim.field_budget = budget
    if bank_size is not None:
        config.views.bank_size = bank_size
    t0 = time.perf_counter()
    h = hl.Highlighter((V, F), config, progress=False)
    t_init = time.perf_counter() - t0
    t0 = time.perf_counter()
    h.primary_view()
    t_primary = time.perf_counter() - t0
    t0 = time.perf_counter()
    h.build_bank()
    t_bank = time.perf_counter() - t0
    rows = []
    for precision in precisions:
        h.config.precision = h.guidance.clip.precision = precision  # the ClipModel computes in this one now
        if h.device.type == "cuda":
            torch.cuda.reset_peak_memory_stats()
        rows.append(measure_precision(h, config, budget, repeats, warmup))
        rows[-1].update({"setup: load+raster bank (s)": t_init + t_bank, "primary view (s)": t_primary})
        rows[-1]["primary / 2500 its"] = t_primary / (2500 * rows[-1]["iteration (s)"])
        rows[-1]["2500 its: result (min)"] = (t_init + t_bank + t_primary + 2500 * rows[-1]["iteration (s)"]) / 60
        rows[-1]["peak RSS (GB)"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
        if h.device.type == "cuda":
            rows[-1]["peak CUDA (GB)"] = torch.cuda.max_memory_allocated() / 1e9
    return rows


def measure_precision(h, config, budget, repeats, warmup) -> dict:
    import torch

    from hl.augment import augment_batch, to_clip_input
    from hl.loop import deterministic
    from hl.shading import anchor_values_to_pixels

    mlp, optimizer, generator = h.new_state()
    clip, guidance = h.guidance.clip, h.guidance
    dev = h.device
    sync = torch.cuda.synchronize if dev.type == "cuda" else None
    exact = budget is None

    views = h.bank.draw(generator)
    images = h.render_field(mlp, views).detach()

    def bare_clip():
        x = images.clone().requires_grad_(True)
        emb = clip.encode_images(to_clip_input(x, clip.image_size, clip.mean, clip.std)).mean(0)
        (-(emb / emb.norm()) @ guidance.text).backward()

    def iteration():
        h.step(mlp, optimizer, generator, exact=exact)

    # parts, forward only, plus the backward of the whole graph and the optimiser step
    parts = {}

    def timed(name, fn):
        if sync:
            sync()
        t = time.perf_counter()
        out = fn()
        if sync:
            sync()
        parts.setdefault(name, []).append(time.perf_counter() - t)
        return out

    def instrumented():
        vs = timed("draw views", lambda: h.bank.draw(generator))
        def field_values():
            if exact:
                union = torch.arange(len(h.anchor_points), device=dev)
            else:
                union = torch.unique(torch.cat([v.anchors for v in vs]))
            return union, mlp(h.anchor_points[union])

        union, values = timed("field", field_values)
        imgs = timed("shading", lambda: h.shader.compose(
            anchor_values_to_pixels(vs, values, union, len(h.anchor_points)), vs))
        aug = timed("augmentation", lambda: augment_batch(imgs, config.augment, generator))
        emb = timed("CLIP forward", lambda: clip.encode_images(to_clip_input(aug, clip.image_size, clip.mean, clip.std)))
        loss = -(emb.mean(0) / emb.mean(0).norm()) @ guidance.text
        optimizer.zero_grad()
        timed("backward (CLIP + field)", loss.backward)
        timed("optimiser", optimizer.step)
        parts.setdefault("field points", []).append(len(union))

    # interleave the two so both see the same machine load; ratio = median of paired ratios
    with deterministic(dev):  # as in hl.loop.optimise
        t_clip, t_iter = paired_times(bare_clip, iteration, repeats, warmup=warmup, sync=sync)
        for _ in range(repeats):
            instrumented()
    row = {"faces": h.mesh.n_faces, "precision": h.config.precision, "vertices": h.mesh.n_vertices,
           "anchors": len(h.anchor_points),
           "field pts/it": int(statistics.median(parts.pop("field points")))}
    row["ratio"] = statistics.median(i / c for c, i in zip(t_clip, t_iter))
    row["overhead (ms)"] = 1000 * statistics.median(i - c for c, i in zip(t_clip, t_iter))
    t_clip, t_iter = statistics.median(t_clip), statistics.median(t_iter)
    row["bare CLIP f+b (s)"], row["iteration (s)"] = t_clip, t_iter
    for name, values in parts.items():
        row[f"{name} (s)"] = statistics.median(values)
    return row


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[5_000, 50_000, 250_000, 1_000_000])
    parser.add_argument("--clip", default="ViT-B-32:random")
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--field-budget", default="2048", help="number or 'exact'")
    parser.add_argument("--precisions", nargs="+", default=["fp32", "auto"], choices=["auto", "fp32", "bf16", "fp16"],
                        help="CLIP precisions to measure (default: fp32 and what auto picks here)")
    parser.add_argument("--bank-size", type=int, default=None,
                        help="views rasterised once (default: the preset's 256; fewer make setup faster)")
    parser.add_argument("--one-process", action="store_true",
                        help="measure every precision of a size in one process on one setup (faster; peak RSS is "
                             "then the process's so far, peak CUDA memory stays per row)")
    parser.add_argument("--json", type=Path, default=None, help="also write the rows to this file (a JSON list)")
    parser.add_argument("--warmup", type=int, default=WARMUP, help="untimed pairs before the timed ones (default 2)")
    parser.add_argument("--one", type=int, help=argparse.SUPPRESS)  # internal: measure one size, print JSON
    args = parser.parse_args()
    budget = None if args.field_budget == "exact" else int(args.field_budget)
    if args.one:
        import logging

        logging.getLogger("hl").setLevel(logging.ERROR)
        for row in measure(args.one, args.clip, args.repeats, args.device, budget, args.precisions, args.bank_size,
                           args.warmup):
            print("RESULT " + json.dumps(row))
        return
    import torch

    from hl.clip_model import resolve_precision
    from hl.runtime import resolve_device

    precisions = list(dict.fromkeys(resolve_precision(p, resolve_device(args.device))[0] for p in args.precisions))
    rows = []
    bank = ([] if args.bank_size is None else ["--bank-size", str(args.bank_size)]) + ["--warmup", str(args.warmup)]
    groups = [precisions] if args.one_process else [[p] for p in precisions]
    for size in args.sizes:
        for group in groups:
            out = subprocess.run([sys.executable, __file__, "--one", str(size), "--clip", args.clip, "--repeats",
                                  str(args.repeats), "--device", args.device, "--field-budget", args.field_budget,
                                  "--precisions", *group, *bank], capture_output=True, text=True)
            lines = [ln for ln in out.stdout.splitlines() if ln.startswith("RESULT ")]
            if out.returncode or len(lines) != len(group):
                print(out.stdout, out.stderr, file=sys.stderr)
                raise SystemExit(f"size {size} ({', '.join(group)}) failed")
            rows += [json.loads(line[7:]) for line in lines]
            print(f"measured {size} faces in {', '.join(group)}", file=sys.stderr)

    device = torch.cuda.get_device_name() if torch.cuda.is_available() and args.device != "cpu" else "CPU"
    title = (f"Highlight iteration vs bare CLIP ({args.clip}, 5 views, field budget {args.field_budget}, "
             f"{device}, {torch.get_num_threads()} threads; medians of {args.repeats})")
    keys = list(rows[0])
    main_keys = ["faces", "precision", "vertices", "anchors", "field pts/it", "bare CLIP f+b (s)", "iteration (s)",
                 "ratio", "overhead (ms)", "setup: load+raster bank (s)", "primary view (s)", "primary / 2500 its",
                 "2500 its: result (min)", "peak RSS (GB)"]
    main_keys += [k for k in keys if k.startswith("peak CUDA")]
    print_table([{k: r[k] for k in main_keys} for r in rows], title)
    part_keys = ["faces", "precision"] + [k for k in keys if k not in main_keys]
    print_table([{k: r[k] for k in part_keys} for r in rows], "Breakdown of an instrumented iteration (forward parts, "
                                                          "then one backward for the whole graph)")
    if args.json is not None:
        args.json.write_text(json.dumps({"title": title, "clip": args.clip, "device": device, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
