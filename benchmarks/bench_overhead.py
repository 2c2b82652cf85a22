"""Where an iteration's time goes besides CLIP: each part, forward + backward, in CPU time.

Each part of :meth:`hl.Highlighter.step` is run alone, forward and backward, on one draw of views.
The part is timed in CPU time of the calling thread (``time.thread_time``) with 1 torch thread,
inside the loop's deterministic context. CPU time hardly moves when other jobs share the
machine, which wall time does. The CLIP is the tiny random one, so the whole step is
mostly overhead. The table ends with the sum of the parts and the measured overhead
(step - bare CLIP), so a remainder shows what no part explains, and with the floor under the
field: the operations of its matrix products and the time they take at the rate of a large
fp32 product on this CPU (the best of three :func:`common.speed_probe` calls, with the same
threads); no fp32 field can cost less.

With ``--threads N`` (N > 1) torch runs N threads and every figure is wall time instead
(the calling thread's CPU time misses the pool's work): whether the parts still add up to
the overhead with a thread pool, or leave a remainder that only the whole step shows.

    python benchmarks/bench_overhead.py                      # 50k faces
    python benchmarks/bench_overhead.py --faces 5000 1000000 --repeats 20
    python benchmarks/bench_overhead.py --threads 2          # wall time, 2 torch threads
    python benchmarks/bench_overhead.py --threads 2 --precision bf16 --field-precision bf16-hidden   # a bf16 field
    PYTHONPATH=/path/to/other/checkout python benchmarks/bench_overhead.py   # the same against another commit
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from common import bumpy_sphere, print_table, speed_probe  # noqa: E402


def field_product_flops(mlp, n_points: int) -> int:
    """Floating-point operations of the field's matrix products, forward + backward, at ``n_points``.

    Each Linear layer (in, out) costs 2 n in out forward and as much for its weight gradient; every
    layer but the first also passes a gradient to its input (the positions need none).
    """
    import torch

    linears = [m for m in mlp.modules() if isinstance(m, torch.nn.Linear)]
    return sum(2 * n_points * m.in_features * m.out_features * (2 if i == 0 else 3) for i, m in enumerate(linears))


def parts(n_faces: int, repeats: int, clip_spec: str, precision: str = "fp32", threads: int = 1,
          field_precision: str = "fp32") -> dict:
    import torch

    import hl
    from hl.augment import augment_batch, to_clip_input
    from hl.loop import deterministic
    from hl.shading import anchor_values_to_pixels

    torch.set_num_threads(threads)
    # a pool's work runs on other threads, which the calling thread's CPU time does not see
    clock = time.thread_time if threads == 1 else time.perf_counter
    V, F = bumpy_sphere(n_faces)
    config = hl.preset("paper", object="sphere", region="bump", clip=clip_spec, device="cpu",
                       precision=precision)
    config.views.primary_view, config.views.bank_size, config.threads = (0.0, 0.0), 16, threads
    h = hl.Highlighter((V, F), config, progress=False)
    h.build_bank()
    mlp, optimizer, generator = h.new_state()
    clip, text = h.guidance.clip, h.guidance.text
    views = h.bank.draw(generator)
    union = torch.unique(torch.cat([v.anchors for v in views]))
    points, n = h.anchor_points[union], len(h.anchor_points)
    values = mlp(points).detach().requires_grad_(True)
    pixel_p = [p.detach().requires_grad_(True) for p in anchor_values_to_pixels(views, values, union, n)]
    images = h.shader.compose(pixel_p, views).detach().requires_grad_(True)
    clip_in = to_clip_input(images, clip.image_size, clip.mean, clip.std).detach()
    for p in mlp.parameters():
        p.grad = torch.zeros_like(p)

    def bare_clip():
        x = clip_in.clone().requires_grad_(True)
        emb = clip.encode_images(x).mean(0)
        (-(emb / emb.norm()) @ text).backward()

    work = {
        "field MLP": lambda: mlp(points).sum().backward(),
        "anchor gather": lambda: torch.cat(anchor_values_to_pixels(views, values, union, n)).sum().backward(),
        "shading + scatter": lambda: h.shader.compose(pixel_p, views).sum().backward(),
        "random perspective": lambda: augment_batch(images, config.augment,
                                                    torch.Generator().manual_seed(0)).sum().backward(),
        "normalisation": lambda: to_clip_input(images, clip.image_size, clip.mean, clip.std).sum().backward(),
        "Adam": optimizer.step,
        "draw views + union": lambda: torch.unique(torch.cat([v.anchors for v in h.bank.draw(generator)])),
    }

    def cpu_ms(fn):
        for _ in range(2):
            fn()
        times = []
        for _ in range(repeats):
            start = clock()
            fn()
            times.append(clock() - start)
        return 1000 * statistics.median(times)

    with deterministic(h.device):
        row = {"faces": h.mesh.n_faces, "CLIP precision": precision, "field precision": field_precision,
               "field pts": len(union), "pixels": sum(len(v.pixels) for v in views)}
        row.update({f"{k} (ms)": cpu_ms(fn) for k, fn in work.items()})
        row["sum of parts (ms)"] = sum(row[f"{k} (ms)"] for k in work)
        # the floor under the field: its products at the rate of a large fp32 product on this CPU
        flops, size, count = field_product_flops(mlp, len(union)), 1024, 20
        rate = 2 * size ** 3 * count / min(speed_probe(count, size) for _ in range(3))
        row["field products (GFLOP)"] = flops / 1e9
        row["CPU fp32 rate (GFLOP/s)"] = rate / 1e9
        row["field products at that rate (ms)"] = 1000 * flops / rate
        pairs = []
        for _ in range(repeats):
            start = clock()
            bare_clip()
            middle = clock()
            h.step(mlp, optimizer, generator)
            pairs.append((middle - start, clock() - middle))
        row["overhead: step - bare CLIP (ms)"] = 1000 * statistics.median(s - c for c, s in pairs)
    return row


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--faces", type=int, nargs="+", default=[50_000])
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--clip", default="hl-tiny:random")
    parser.add_argument("--precision", default="fp32", choices=["fp32", "bf16", "fp16"], help="CLIP's precision")
    parser.add_argument("--field-precision", default="fp32", choices=["fp32", "bf16", "bf16-hidden"],
                        help="the field's training arithmetic: an experiment (bench_precision.py's train_field_in_bf16)")
    parser.add_argument("--threads", type=int, default=1,
                        help="torch threads (default 1: CPU time; more: wall time, the pool's work included)")
    args = parser.parse_args()
    import logging

    logging.getLogger("hl").setLevel(logging.ERROR)
    if args.threads < 1:
        parser.error("--threads must be at least 1")
    if args.field_precision != "fp32":
        from bench_precision import train_field_in_bf16

        train_field_in_bf16(hidden_only=args.field_precision == "bf16-hidden")
    rows = [parts(n, args.repeats, args.clip, args.precision, args.threads, args.field_precision) for n in args.faces]
    what = "CPU time" if args.threads == 1 else "wall time"
    print_table(rows, f"{what} per part of an iteration, forward + backward ({args.threads} torch thread"
                      f"{'s' * (args.threads > 1)}, {args.clip}, medians of {args.repeats})")


if __name__ == "__main__":
    main()
