"""Does reduced precision change results? CLIP's image encoder in bf16/fp16 against fp32.

Renders of a real mesh (default ../shared/data/demo/dog.obj, the paper's dog)
go through CLIP with random weights (no weights can be downloaded here). Each
part fits in a few minutes on a 2-core CPU; run them one at a time:

    python benchmarks/bench_precision.py gradients          # ViT-B/32 along an fp32 run: pixel gradients, similarity
    python benchmarks/bench_precision.py run --precision fp32   # one 300-iteration run, cached; then the table
    python benchmarks/bench_precision.py run --precision bf16   # ... compared with the cached fp32 run
    python benchmarks/bench_precision.py run --precision fp32 --threads 1   # control: fp32 summed in another order
    python benchmarks/bench_precision.py run --precision fp32 --field-precision bf16   # the field trained under bf16
    python benchmarks/bench_precision.py run --precision fp32 --field-precision bf16-hidden   # ... its first and last layer in fp32
    python benchmarks/bench_precision.py large              # ViT-L/14 on a few views: embeddings and gradients
    python benchmarks/bench_precision.py speed              # fp32 vs bf16 per CPU instruction set (why auto measures)

Add ``--device cuda`` on a GPU (``speed`` then times the GPU only).

Gradients are taken w.r.t. the pixels CLIP receives (the augmented renders,
before normalisation), since everything before that is fp32. "fp16 unscaled"
is fp16 without the gradient scaling of :class:`hl.clip_model.Fp16GradScale`,
to show what the scaling is for. On a CPU, fp16 numerics are right but its
speed is not representative of a GPU's.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from common import paired_times, print_table  # noqa: E402

DEFAULT_MESH = Path(__file__).resolve().parents[2] / "shared" / "data" / "demo" / "dog.obj"
DEFAULT_CACHE = Path(os.environ.get("TMPDIR", "/tmp")) / "hl-bench-precision"
#: Compared with fp32 in the agreement tables; "fp16 unscaled" turns the fp16 gradient scaling off.
VARIANTS = ("bf16", "fp16", "fp16 unscaled")
ISAS = ("ALL", "AVX512_CORE_BF16", "AVX512_CORE")


def highlighter(args, clip: str, precision: str = "fp32", iterations: int = 0, threads: int = 0):
    """A Highlighter on the benchmark mesh (primary view fixed: the ring search is not what is measured)."""
    import hl

    if not Path(args.mesh).is_file():
        raise SystemExit(f"{args.mesh}: mesh not found (the shared data folder is needed, or pass --mesh)")
    config = hl.preset("paper", object=args.object, region=args.region, clip=clip, device=args.device,
                       precision=precision)
    config.views.primary_view = (0.0, 0.0)
    config.optim.iterations, config.threads = iterations, threads
    return hl.Highlighter(args.mesh, config, progress=False)


def similarity_and_gradient(clip, text, pixels, variant: str):
    """(similarity, per-view embeddings (B, D), d similarity / d pixels) with CLIP in ``variant``."""
    from hl.augment import to_clip_input

    precision = variant.split()[0]
    scale = clip._fp16_scale.scale
    if variant == "fp16 unscaled":
        clip._fp16_scale.scale = 1.0
    try:
        x = pixels.detach().clone().requires_grad_(True)
        emb = clip.encode_images(to_clip_input(x, clip.image_size, clip.mean, clip.std), precision)
        mean = emb.mean(0)
        similarity = (mean / mean.norm()) @ text
        similarity.backward()
    finally:
        clip._fp16_scale.scale = scale
    return float(similarity.detach()), emb.detach(), x.grad


def agreement(clip, text, batches, variants=VARIANTS) -> list[dict]:
    """Agreement of each variant with fp32 over ``batches`` of CLIP input pixels (B, 3, S, S)."""
    import torch

    stats = {v: {"grad": [], "err": [], "sim": [], "emb": []} for v in variants}
    for pixels in batches:
        s32, e32, g32 = similarity_and_gradient(clip, text, pixels, "fp32")
        for v in variants:
            s, e, g = similarity_and_gradient(clip, text, pixels, v)
            d = stats[v]
            cosine = torch.nn.functional.cosine_similarity(g.double().flatten(), g32.double().flatten(), dim=0)
            d["grad"].append(1 - float(cosine))
            d["err"].append(float((g - g32).norm() / g32.norm()))
            d["sim"].append(abs(s - s32))
            d["emb"].append(1 - float(torch.nn.functional.cosine_similarity(e.double(), e32.double()).min()))
    # 1 - cosine, so that 0.99996 and 0.9999 do not both print as 1
    return [{"vs fp32": v, "batches": len(batches),
             "1 - gradient cosine (median)": statistics.median(d["grad"]),
             "1 - gradient cosine (worst)": max(d["grad"]),
             "gradient rel. error (median)": statistics.median(d["err"]),
             "|Δ similarity| (median)": statistics.median(d["sim"]), "|Δ similarity| (max)": max(d["sim"]),
             "1 - embedding cosine (worst view)": max(d["emb"])} for v, d in stats.items()]


def part_gradients(args):
    """Walk an fp32 run of ``--iterations`` steps; at each, compare every variant on that step's CLIP input."""
    from hl.augment import augment_batch

    h = highlighter(args, args.clip)
    h.build_bank()
    mlp, optimizer, generator = h.new_state()
    clip, text = h.guidance.clip, h.guidance.text
    batches, similarities = [], []
    for _ in range(args.iterations):
        views = h.bank.draw(generator)
        augmented = augment_batch(h.render_field(mlp, views), h.config.augment, generator)
        pixels = augmented.detach()
        batches.append(pixels)
        s32, _, g32 = similarity_and_gradient(clip, text, pixels, "fp32")
        similarities.append(s32)
        optimizer.zero_grad(set_to_none=True)
        augmented.backward(-g32)  # the fp32 step: loss = -similarity
        optimizer.step()
    rows = agreement(clip, text, batches)
    print_table(rows, f"{args.clip} on {Path(args.mesh).name}, {args.iterations} iterations of an fp32 run, "
                      f"{h.config.views.n_views} views each ({h.device.type})")
    print(f"\nFor scale: the fp32 similarity itself varies by {statistics.stdev(similarities):.3g} (std) between "
          f"these iterations' view draws (mean {statistics.mean(similarities):.3g}).")


def train_field_in_bf16(hidden_only: bool = False):
    """Make :class:`hl.field.FieldMLP` compute its training forward (and so its backward) under bf16 autocast.

    An experiment, in this process only: whether a bf16 field, 2.6x faster on CPUs with bf16
    instructions, changes the result more than fp32's own rounding. The weights and Adam stay fp32,
    and the saved probabilities are evaluated in fp32 (:func:`hl.field.class_scores` calls the
    layers, not ``forward``).

    With ``hidden_only`` only the width x width layers compute in bf16; the first layer (xyz ->
    width) and the last (width -> 2) stay fp32. Those two hold under 1 % of the products, but
    under autocast the first rounds the positions themselves to 8 bits of mantissa: by up to
    0.003 in the unit frame, a fifth of the median edge on the 22k-vertex horse.
    """
    import torch
    from hl.field import FieldMLP

    def forward(self, x):
        if not hidden_only:
            with torch.autocast(x.device.type, dtype=torch.bfloat16):
                scores = self.net(x)
            return torch.softmax(scores.float(), dim=-1)[:, 1]
        first, *hidden, last = self.net  # hidden: (ReLU, LayerNorm), then depth x (Linear, ReLU, LayerNorm)
        h = first(x)
        with torch.autocast(x.device.type, dtype=torch.bfloat16):
            for layer in hidden:
                h = layer(h)
        return torch.softmax(last(h.float()), dim=-1)[:, 1]

    FieldMLP.forward = forward


def cache_file(args, precision: str) -> Path:
    name = f"{Path(args.mesh).stem}-{args.clip.replace(':', '_').replace('/', '_')}-{args.iterations}it-" \
           f"seed{args.seed}-{args.device}-{precision}.npz"
    return Path(args.cache) / name


def part_run(args):
    """One same-seed run in ``--precision`` (cached), then the table against the cached fp32 run."""
    import hl

    label = args.precision + (f"-{args.threads}thread" if args.threads else "")
    if args.field_precision != "fp32":
        label += {"bf16": "-bf16field", "bf16-hidden": "-bf16hiddenfield"}[args.field_precision]
        train_field_in_bf16(hidden_only=args.field_precision == "bf16-hidden")
    path = cache_file(args, label)
    if not path.is_file():
        h = highlighter(args, args.clip, args.precision, args.iterations, args.threads)
        h.config.optim.seed = args.seed
        start = time.perf_counter()
        result = h.run()
        wall = time.perf_counter() - start
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, p0=result.snapshots[0][1], p=result.probabilities, wall=wall,
                 seconds=[r["seconds"] for r in result.history], similarity=[r["similarity"] for r in result.history])
        print(f"ran {label}: {wall:.0f} s, cached in {path}", file=sys.stderr)
    pattern = cache_file(args, "*")
    cached = {f.name[len(pattern.name) - 5:-4]: f for f in sorted(pattern.parent.glob(pattern.name))}
    runs = {label: np.load(cached[label]) for label in sorted(cached, key=lambda k: (k != "fp32", "thread" in k, k))}
    if "fp32" not in runs:
        print("no fp32 run cached yet: run with --precision fp32 for the comparison", file=sys.stderr)
        return
    ref = runs["fp32"]
    threshold = hl.HighlightConfig().threshold
    rows = []
    for label, r in runs.items():
        seconds = r["seconds"]
        flips = int(np.sum((r["p"] >= threshold) != (ref["p"] >= threshold)))
        rows.append({
            "run": label,
            "corr(p) vs fp32": f"{np.corrcoef(r['p'], ref['p'])[0, 1]:.5f}",
            "corr(p - p0) vs fp32": f"{np.corrcoef(r['p'] - r['p0'], ref['p'] - ref['p0'])[0, 1]:.5f}",
            "mask differs from fp32": f"{flips / len(r['p']):.2%} ({flips} of {len(r['p'])})",
            "mask share": float(np.mean(r["p"] >= threshold)),
            "mask changed since it 0": float(np.mean((r["p"] >= threshold) != (r["p0"] >= threshold))),
            "similarity, last 50 its": float(np.mean(r["similarity"][-50:])),
            "s/it (median)": float(np.median(seconds)),
            "wall (s)": float(r["wall"]),
        })
    print_table(rows, f"{args.iterations}-iteration runs, seed {args.seed}, {args.clip} on {Path(args.mesh).name} "
                      f"({args.object} / {args.region}), {args.device}")


def part_large(args):
    """ViT-L/14 agreement on ``--repeats`` batches of renders (the initial field, augmented)."""
    import torch

    from hl.augment import augment_batch

    h = highlighter(args, args.large_clip)
    h.build_bank()
    mlp, _, generator = h.new_state()
    clip, text = h.guidance.clip, h.guidance.text
    with torch.no_grad():
        batches = [augment_batch(h.render_field(mlp, h.bank.draw(generator)), h.config.augment, generator)
                   for _ in range(args.repeats)]
    rows = agreement(clip, text, batches, args.variants)
    print_table(rows, f"{args.large_clip} on {Path(args.mesh).name}: {args.repeats} batches of "
                      f"{h.config.views.n_views} views ({h.device.type})")


def part_speed(args):
    """fp32 vs bf16/fp16 CLIP forward+backward; on CPU once per oneDNN instruction-set limit."""
    if args.isa_child:
        print("RESULT " + json.dumps(speed_row(args)))
        return
    import torch

    cuda = args.device.startswith("cuda") or (args.device == "auto" and torch.cuda.is_available())
    rows = []
    for isa in (["(GPU)"] if cuda else ISAS):
        env = dict(os.environ) if cuda else {**os.environ, "ONEDNN_MAX_CPU_ISA": isa}
        out = subprocess.run([sys.executable, __file__, "speed", "--isa-child", "--clip", args.clip, "--device",
                              args.device, "--repeats", str(args.repeats)], env=env, capture_output=True, text=True)
        line = [ln for ln in out.stdout.splitlines() if ln.startswith("RESULT ")]
        if out.returncode or not line:
            print(out.stdout, out.stderr, file=sys.stderr)
            raise SystemExit(f"speed measurement under {isa} failed")
        rows.append({"ONEDNN_MAX_CPU_ISA": isa, **json.loads(line[0][7:])})
    print_table(rows, f"{args.clip} forward+backward, 5 views of 224 px, random pixels; paired medians of "
                      f"{args.repeats} ({'GPU' if cuda else f'CPU, {torch.get_num_threads()} threads'})")


def speed_row(args) -> dict:
    import torch

    from hl.clip_model import load_clip
    from hl.runtime import resolve_device

    device = resolve_device(args.device)
    clip = load_clip(args.clip, device, "fp32")
    text = clip.encode_text("a dog with a hat")
    pixels = torch.rand(5, 3, clip.image_size, clip.image_size, generator=torch.Generator().manual_seed(0)).to(device)
    sync = torch.cuda.synchronize if device.type == "cuda" else None
    fp32, row = [], {}
    # fp16 without oneDNN's AVX512-FP16 kernels falls back to reference code (25 s here): only timed unrestricted
    unrestricted = device.type == "cuda" or os.environ.get("ONEDNN_MAX_CPU_ISA", "ALL") == "ALL"
    for other in ("bf16", "fp16") if unrestricted else ("bf16",):  # each paired with its own fp32 runs
        t32, t = paired_times(lambda: similarity_and_gradient(clip, text, pixels, "fp32"),
                              lambda: similarity_and_gradient(clip, text, pixels, other), args.repeats, sync=sync)
        fp32 += t32
        row[f"{other} (s)"] = statistics.median(t)
        row[f"{other} speed-up"] = statistics.median(a / b for a, b in zip(t32, t))
    row.setdefault("fp16 (s)", "-")
    row.setdefault("fp16 speed-up", "-")
    return {"fp32 (s)": statistics.median(fp32), **row}


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("part", choices=["gradients", "run", "large", "speed"])
    parser.add_argument("--mesh", default=str(DEFAULT_MESH))
    parser.add_argument("--object", default="dog")
    parser.add_argument("--region", default="hat")
    parser.add_argument("--clip", default="ViT-B-32:random")
    parser.add_argument("--large-clip", default="ViT-L-14:random")
    parser.add_argument("--device", default="auto")
    parser.add_argument("--precision", default="bf16", choices=["fp32", "bf16", "fp16"], help="run: which run")
    parser.add_argument("--iterations", type=int, default=None,
                        help="gradients: fp32 steps walked (default 40); run: iterations (default 300)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=0,
                        help="run: torch threads (another count changes only the order of fp32 sums: a control)")
    parser.add_argument("--repeats", type=int, default=None, help="large: batches (default 2); speed: pairs (7)")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), help="large: variants compared")
    parser.add_argument("--field-precision", default="fp32", choices=["fp32", "bf16", "bf16-hidden"],
                        help="run: the field's training arithmetic (an experiment, see train_field_in_bf16)")
    parser.add_argument("--cache", default=str(DEFAULT_CACHE), help="run: folder of cached runs")
    parser.add_argument("--isa-child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.iterations is None:
        args.iterations = 300 if args.part == "run" else 40
    if args.repeats is None:
        args.repeats = 2 if args.part == "large" else 7
    logging.getLogger("hl").setLevel(logging.ERROR)
    {"gradients": part_gradients, "run": part_run, "large": part_large, "speed": part_speed}[args.part](args)


if __name__ == "__main__":
    main()
