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


def measure(n_faces: int, clip_spec: str, repeats: int, device: str, budget, precision: str) -> dict:
    import torch

    import hl
    from hl.augment import augment_batch, to_clip_input
    from hl.shading import anchor_values_to_pixels

    V, F = bumpy_sphere(n_faces)
    config = hl.preset("paper", object="sphere", region="bump", clip=clip_spec, device=device, precision=precision)
    config.optim.field_budget = budget
    t0 = time.perf_counter()
    h = hl.Highlighter((V, F), config, progress=False)
    t_init = time.perf_counter() - t0
    t0 = time.perf_counter()
    h.primary_view()
    t_primary = time.perf_counter() - t0
    t0 = time.perf_counter()
    h.build_bank()
    t_bank = time.perf_counter() - t0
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
    t_clip, t_iter = paired_times(bare_clip, iteration, repeats, sync=sync)
    for _ in range(repeats):
        instrumented()
    row = {"faces": len(F), "precision": h.config.precision, "vertices": len(V), "anchors": len(h.anchor_points),
           "field pts/it": int(statistics.median(parts.pop("field points")))}
    row["ratio"] = statistics.median(i / c for c, i in zip(t_clip, t_iter))
    t_clip, t_iter = statistics.median(t_clip), statistics.median(t_iter)
    row["bare CLIP f+b (s)"], row["iteration (s)"] = t_clip, t_iter
    for name, values in parts.items():
        row[f"{name} (s)"] = statistics.median(values)
    row["setup: load+raster bank (s)"] = t_init + t_bank
    row["primary view (s)"] = t_primary
    row["primary / 2500 its"] = t_primary / (2500 * t_iter)
    row["2500 its: result (min)"] = (t_init + t_bank + t_primary + 2500 * t_iter) / 60
    row["peak RSS (GB)"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
    if dev.type == "cuda":
        row["peak CUDA (GB)"] = torch.cuda.max_memory_allocated() / 1e9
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
    parser.add_argument("--one", type=int, help=argparse.SUPPRESS)  # internal: measure one size, print JSON
    args = parser.parse_args()
    budget = None if args.field_budget == "exact" else int(args.field_budget)
    if args.one:
        import logging

        logging.getLogger("hl").setLevel(logging.ERROR)
        row = measure(args.one, args.clip, args.repeats, args.device, budget, args.precisions[0])
        print("RESULT " + json.dumps(row))
        return
    import torch

    from hl.clip_model import resolve_precision
    from hl.runtime import resolve_device

    precisions = list(dict.fromkeys(resolve_precision(p, resolve_device(args.device))[0] for p in args.precisions))
    rows = []
    for size in args.sizes:
        for precision in precisions:
            out = subprocess.run([sys.executable, __file__, "--one", str(size), "--clip", args.clip, "--repeats",
                                  str(args.repeats), "--device", args.device, "--field-budget", args.field_budget,
                                  "--precisions", precision], capture_output=True, text=True)
            line = [ln for ln in out.stdout.splitlines() if ln.startswith("RESULT ")]
            if out.returncode or not line:
                print(out.stdout, out.stderr, file=sys.stderr)
                raise SystemExit(f"size {size} ({precision}) failed")
            rows.append(json.loads(line[0][7:]))
            print(f"measured {size} faces in {precision}", file=sys.stderr)

    device = torch.cuda.get_device_name() if torch.cuda.is_available() and args.device != "cpu" else "CPU"
    title = (f"Highlight iteration vs bare CLIP ({args.clip}, 5 views, field budget {args.field_budget}, "
             f"{device}, {torch.get_num_threads()} threads; medians of {args.repeats})")
    keys = list(rows[0])
    main_keys = ["faces", "precision", "vertices", "anchors", "field pts/it", "bare CLIP f+b (s)", "iteration (s)",
                 "ratio", "setup: load+raster bank (s)", "primary view (s)", "primary / 2500 its",
                 "2500 its: result (min)", "peak RSS (GB)"]
    main_keys += [k for k in keys if k.startswith("peak CUDA")]
    print_table([{k: r[k] for k in main_keys} for r in rows], title)
    part_keys = ["faces", "precision"] + [k for k in keys if k not in main_keys]
    print_table([{k: r[k] for k in part_keys} for r in rows], "Breakdown of an instrumented iteration (forward parts, "
                                                          "then one backward for the whole graph)")


if __name__ == "__main__":
    main()
