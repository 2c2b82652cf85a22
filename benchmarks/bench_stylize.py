"""``hl stylize``: recovery of a known style through the renderer, and the cost of an iteration.

**recovery** (quality; shared lock): on meshes of ../shared/data, a known
style (a colour pattern with a smooth and a high-frequency part, plus
Gaussian bumps of 1 % of the bounding-box diagonal along the normal) is fitted
with ``StyleTargetGuidance`` through the same renderer, views and optimiser
as a CLIP run (paper preset but the learning rate, no CLIP; the target loss
compares the pixels where fit and target see the same face, its gray term
weighted ``--geometry-weight``). Then, on 8 views *not used in fitting*
(same distribution, another seed): PSNR of the coloured renders (whole image,
and on the object's pixels only), per-vertex colour RMSE on the vertices
those views see, the correlation of recovered and true displacement there,
and the median angle between recovered and true face normals of the
displaced surface (faces seen).

**cost** (timing; exclusive lock, one size per process): an iteration against
the bare CLIP forward + backward of the same images (9 terms x 5 views = 45
with the paper preset, one batch), with ``ViT-B-32:random``, on bumpy spheres
of about 5k, 100k and 1M faces, per CLIP precision; its parts; the projected
time of a paper-length run (1500 iterations). The scene of the displaced
mesh is rebuilt as hl chooses by size (every iteration below 250k faces,
every 4 above: embreex has no refit, a rebuild is a new scene, 2 s at 1M
faces) or every ``--raster-every k`` iterations; for k > 1 the iteration is
timed without the rebuild and the rebuild's time over k is added.

    python benchmarks/bench_stylize.py recovery                      # 4 meshes, 1500 iterations
    python benchmarks/bench_stylize.py recovery --meshes dog --iterations 300 --resolution 96
    python benchmarks/bench_stylize.py cost --sizes 5000 --precisions fp32 --repeats 3
    python benchmarks/bench_stylize.py cost --sizes 1000000 --precisions fp32 --raster-every 1
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from common import bumpy_sphere, paired_times, print_table, speed_probe  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
#: name -> (path under ../shared/data, up axis)
MESHES = {
    "dog": ("demo/dog.obj", "y"),
    "camel": ("demo/camel_b.obj", "y"),
    "human": ("labelled/psb/Human/9.off", "y"),
    "spot": ("demo/spot.obj", "y"),
    "candle": ("demo/candle.obj", "y"),
    "knight": ("demo/decimated-knight.off", "y"),
}
#: Height of the target's bumps: a share of the bounding-box diagonal.
BUMP_HEIGHT = 0.01


# -- the known style ------------------------------------------------------------------------------

def known_style(V: np.ndarray, F: np.ndarray, unit: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Target colours (n, 3) in [0, 1] and displacement (n,) in mesh units for a mesh.

    Colours: a smooth part (about half a cycle across the object) plus a
    high-frequency part (4 cycles per unit of the normalised frame, and a
    3 x 3 checker of sines). Displacement: 10 Gaussian bumps (std 0.08 in the
    normalised frame) of height ``BUMP_HEIGHT`` of the diagonal, at random vertices.
    """
    u = unit
    smooth = 0.5 + 0.3 * np.stack([np.sin(math.pi * u[:, 0] + 0.3), np.sin(0.8 * math.pi * u[:, 1] + 1.0),
                                   np.cos(math.pi * u[:, 2])], axis=1)
    stripes = 0.15 * np.sin(2 * math.pi * 4 * u[:, 1])
    checker = 0.12 * np.sin(2 * math.pi * 3 * u[:, 0]) * np.sin(2 * math.pi * 3 * u[:, 2])
    colors = np.clip(smooth + np.stack([stripes, -stripes + checker, checker], axis=1), 0.02, 0.98)
    rng = np.random.default_rng(seed)
    used = np.unique(F)
    centres = u[rng.choice(used, size=10, replace=False)]
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    dist2 = ((u[:, None, :] - centres[None]) ** 2).sum(axis=2)
    bumps = np.clip(np.exp(-0.5 * dist2 / 0.08 ** 2).sum(axis=1), 0, 1)
    return colors.astype(np.float32), (BUMP_HEIGHT * diag * bumps)


def heldout_metrics(result, colors_t: np.ndarray, d_t: np.ndarray, n_views: int = 8, seed: int = 1234) -> dict:
    """The recovery metrics of a finished stylization against its target (module docstring)."""
    import torch

    from hl.camera import sample_views
    from hl.stylize.render import DisplacedRenderer, vertex_normals

    config = result.config
    normalizer = result.field.normalizer
    U, F = normalizer.to_unit(result.mesh.V), result.mesh.F
    N = vertex_normals(U, F)
    v = config.views
    views = sample_views(n_views, v.primary_view, v.azim_std, v.elev_std, np.random.default_rng(seed))

    def render(colors, d_mesh):
        r = DisplacedRenderer(U, F, N, config.render, torch.device("cpu"))
        d = (np.asarray(d_mesh, np.float64) * normalizer.scale).astype(np.float32)
        r.build_scene(d)
        hits = r.cast(views)
        with torch.no_grad():
            images, _ = r.images(hits, torch.as_tensor(d), torch.as_tensor(colors, dtype=torch.float32), gray=False)
        return images.numpy(), hits

    got, hits_r = render(result.colors, result.displacement)
    # the truth as a result holds it (float32), so that a fit that lands on it scores inf
    want, hits_t = render(np.asarray(colors_t, np.float32), np.asarray(d_t, np.float32))
    mse = float(np.mean((got - want) ** 2))
    covered = np.zeros(got.shape[0] * got.shape[2] * got.shape[3], bool)
    size = got.shape[2] * got.shape[3]
    for i, (a, b) in enumerate(zip(hits_r, hits_t)):
        covered[a.pixels.numpy() + i * size] = True
        covered[b.pixels.numpy() + i * size] = True
    diff = ((got - want) ** 2).transpose(0, 2, 3, 1).reshape(-1, 3)
    mse_object = float(diff[covered].mean())
    seen = np.unique(np.concatenate([h.faces.numpy().ravel() for h in hits_t]))
    rmse = float(np.sqrt(np.mean((result.colors[seen] - colors_t[seen]) ** 2)))
    corr = float(np.corrcoef(result.displacement[seen], d_t[seen])[0, 1])
    Vr = result.mesh.V + result.displacement.astype(np.float64)[:, None] * result.normals
    Vt = result.mesh.V + d_t[:, None] * result.normals
    face_ids = np.unique(np.concatenate([h.fid.numpy() for h in hits_t]))

    def face_normals(V):
        n = np.cross(V[F[face_ids, 1]] - V[F[face_ids, 0]], V[F[face_ids, 2]] - V[F[face_ids, 0]])
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)

    cos = np.clip(np.einsum("ij,ij->i", face_normals(Vr), face_normals(Vt)), -1, 1)
    def psnr(mse):
        return math.inf if mse == 0 else 10 * math.log10(1 / mse)

    return {"PSNR (dB)": psnr(mse), "PSNR object (dB)": psnr(mse_object),
            "colour RMSE": rmse, "displacement corr": corr, "normal error (deg, median)":
            float(np.degrees(np.median(np.arccos(cos)))), "seen vertices": len(seen)}


def recovery(name: str, iterations: int, resolution: int, budget, seed: int, lr: float, threads: int,
             geometry_weight: float = 1.0, same_face: bool = False, raster_every: int = 0) -> dict:
    import hl
    from hl.normalize import Normalizer

    rel, up = MESHES[name]
    mesh = hl.load_mesh(DATA / rel)
    unit = Normalizer.fit(mesh.V, up).to_unit(mesh.V)
    colors_t, d_t = known_style(mesh.V, mesh.F, unit, seed)
    config = hl.style_preset("paper", up=up, threads=threads)
    config.optim.iterations, config.optim.field_budget, config.optim.seed = iterations, budget, seed
    config.optim.lr = lr
    config.optim.checkpoint_every = 0
    config.render.resolution = resolution
    config.render.raster_every = raster_every
    config.views.primary_view = (0.0, 0.0)
    t0 = time.perf_counter()
    guidance = hl.StyleTargetGuidance(colors_t, d_t, same_face=same_face, geometry_weight=geometry_weight)
    result = hl.stylize(mesh, config=config, guidance=guidance, progress="none")
    seconds = time.perf_counter() - t0
    row = {"mesh": name, "vertices": mesh.n_vertices, "faces": mesh.n_faces,
           "anchors": "exact" if budget is None or mesh.n_vertices <= budget else budget, "iterations": iterations}
    row.update(heldout_metrics(result, colors_t, d_t))
    start = np.mean([h["loss"] for h in result.history[:10]])
    end = np.mean([h["loss"] for h in result.history[-10:]])
    row["loss start/end"] = f"{start:.2e}/{end:.2e}"
    row["minutes"] = seconds / 60
    return row


# -- cost ---------------------------------------------------------------------------------------------

def measure_cost(n_faces: int, clip_spec: str, repeats: int, precision: str, budget, preset: str,
                 warmup: int = 1, raster_every: int = 0) -> dict:
    import torch

    import hl
    from hl.stylize.stylizer import Stylizer

    V, F = bumpy_sphere(n_faces)
    config = hl.style_preset(preset, prompt="a sphere made of stone", clip=clip_spec, precision=precision,
                             device="cpu")
    config.optim.field_budget = budget
    config.views.primary_view = (0.0, 0.0)
    config.render.raster_every = raster_every
    t0 = time.perf_counter()
    s = Stylizer((V, F), config, progress="none")
    t_init = time.perf_counter() - t0
    raster_every = s.config.render.raster_every  # 0 (automatic) resolved by the mesh's size
    mlp, optimizer, generator = s.new_state()
    guidance = s.guidance
    angles = s.draw_views(generator)
    colored, gray, hits = s.render(mlp, angles, rebuild=True)
    images = guidance.augmented(colored.detach(), gray.detach(), generator).detach()
    b = len(hits)

    def bare_clip():
        x = images.clone().requires_grad_(True)
        emb = guidance._embed(x)
        mean = emb.view(-1, b, emb.shape[-1]).mean(dim=1)
        (-((mean / mean.norm(dim=1, keepdim=True)) @ guidance.text).sum()).backward()

    counter = [0]

    def iteration():
        # raster_every 1: every step rebuilds the scene. Else the steps timed do not rebuild (iteration 1 mod k)
        # and the rebuild, timed apart, is added over k (pairing blocks of k steps would take k times as long).
        s.step(mlp, optimizer, generator, counter[0] if raster_every == 1 else 1)
        counter[0] += 1

    parts: dict[str, list] = {}

    def timed(name, fn):
        t = time.perf_counter()
        out = fn()
        parts.setdefault(name, []).append(time.perf_counter() - t)
        return out

    def instrumented():
        a = timed("draw views", lambda: s.draw_views(generator))
        colors, d = timed("field + interpolation", lambda: s.vertex_values(mlp))
        timed("scene rebuild", lambda: s.renderer.build_scene(d.detach().numpy()))
        h = timed("ray cast", lambda: s.renderer.cast(a))
        c, g = timed("deferred shading", lambda: s.renderer.images(h, d, colors, True))
        aug = timed("augmentation", lambda: guidance.augmented(c, g, generator))
        emb = timed("CLIP forward", lambda: guidance._embed(aug))
        mean = emb.view(-1, b, emb.shape[-1]).mean(dim=1)
        loss = -((mean / mean.norm(dim=1, keepdim=True)) @ guidance.text).sum()
        optimizer.zero_grad()
        timed("backward (CLIP + rest)", loss.backward)
        timed("optimiser", optimizer.step)

    from hl.loop import deterministic

    probe = speed_probe()
    with deterministic(torch.device("cpu")):
        t_clip, t_iter = paired_times(bare_clip, iteration, repeats, warmup=warmup)
        for _ in range(max(1, repeats // 2)):
            instrumented()
    rebuild = 0.0 if raster_every == 1 else statistics.median(parts["scene rebuild"]) / raster_every
    t_iter = [t + rebuild for t in t_iter]
    row = {"faces": len(F), "precision": s.config.precision, "vertices": len(V),
           "field points": len(s.anchor_points), "CLIP images": len(images), "scene rebuilt every": raster_every}
    row["ratio"] = statistics.median(i / c for c, i in zip(t_clip, t_iter))
    t_clip, t_iter = statistics.median(t_clip), statistics.median(t_iter)
    row["bare CLIP f+b (s)"], row["iteration (s)"] = t_clip, t_iter
    for name, values in parts.items():
        row[f"{name} (s)"] = statistics.median(values)
    row["setup (s)"] = t_init
    row["1500 its (h)"] = (t_init + 1500 * t_iter) / 3600
    row["peak RSS (GB)"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
    row["speed probe before/after (s)"] = f"{probe:.2f}/{speed_probe():.2f}"
    return row


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="what", required=True)
    r = sub.add_parser("recovery")
    r.add_argument("--meshes", nargs="+", default=["knight", "human", "dog", "camel"], choices=sorted(MESHES))
    r.add_argument("--iterations", type=int, default=1500)
    r.add_argument("--resolution", type=int, default=224)
    r.add_argument("--field-budget", default="4096", help="number or 'exact'")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--lr", type=float, default=5e-3,
                   help="Adam's starting rate (default 5e-3: Text2Mesh's 5e-4 is for CLIP's loss; with the image "
                        "loss it left the colour RMSE at 0.145 after 120 iterations on the dog, 5e-3 at 0.048)")
    r.add_argument("--geometry-weight", type=float, default=64.0,
                   help="weight of the gray (relief) term of StyleTargetGuidance (default 64; dog, 400 iterations, "
                        "same-face pixels: displacement correlation 0.639 at weight 1, 0.9998 at 64)")
    r.add_argument("--pixels", choices=["same-face", "both-covered"], default="same-face",
                   help="pixels the target loss compares: where fit and target see the same face (default), or "
                        "every pixel both cover")
    r.add_argument("--threads", type=int, default=1,
                   help="torch threads (default 1: on a shared 2-core CPU two threads spent most of an iteration "
                        "waiting on each other, 2.8 s against 0.5 s; run two processes instead)")
    r.add_argument("--raster-every", type=int, default=0,
                   help="rebuild the ray-casting scene every this many iterations (default 0: hl's automatic "
                        "choice by size)")
    r.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    c = sub.add_parser("cost")
    c.add_argument("--sizes", type=int, nargs="+", default=[5_000, 100_000, 1_000_000])
    c.add_argument("--clip", default="ViT-B-32:random")
    c.add_argument("--repeats", type=int, default=3)
    c.add_argument("--precisions", nargs="+", default=["fp32", "bf16"], choices=["auto", "fp32", "bf16", "fp16"])
    c.add_argument("--field-budget", default="4096", help="number or 'exact'")
    c.add_argument("--preset", default="paper", choices=["paper", "fast"])
    c.add_argument("--warmup", type=int, default=1, help="unmeasured pairs first (default 1)")
    c.add_argument("--raster-every", type=int, default=0,
                   help="rebuild the ray-casting scene every this many iterations (default 0: hl's automatic "
                        "choice by size); above 1, the iteration is a step without a rebuild plus the "
                        "rebuild's time over this number")
    c.add_argument("--one", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    budget = None if args.field_budget == "exact" else int(args.field_budget)
    import logging

    logging.getLogger("hl").setLevel(logging.ERROR)
    if args.what == "recovery":
        if not DATA.is_dir():
            raise SystemExit(f"{DATA}: the shared meshes are not here; the recovery benchmark needs them")
        rows = []
        for name in args.meshes:
            rows.append(recovery(name, args.iterations, args.resolution, budget, args.seed, args.lr, args.threads,
                                 args.geometry_weight, args.pixels == "same-face", args.raster_every))
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
        print_table(rows, f"Recovery of a known style through the renderer (StyleTargetGuidance with geometry "
                          f"weight {args.geometry_weight:g} on {args.pixels} pixels, paper preset but "
                          f"lr {args.lr:g}, {args.resolution} px, field budget {args.field_budget}, "
                          f"scene rebuilt every {args.raster_every or 'auto'} iteration(s), "
                          f"{args.threads} thread(s); metrics on 8 held-out views)")
        return
    if args.one:
        row = measure_cost(args.one, args.clip, args.repeats, args.precisions[0], budget, args.preset, args.warmup,
                           args.raster_every)
        print("RESULT " + json.dumps(row))
        return
    rows = []
    for size in args.sizes:
        for precision in args.precisions:
            out = subprocess.run([sys.executable, __file__, "cost", "--one", str(size), "--clip", args.clip,
                                  "--repeats", str(args.repeats), "--warmup", str(args.warmup),
                                  "--field-budget", args.field_budget,
                                  "--precisions", precision, "--preset", args.preset,
                                  "--raster-every", str(args.raster_every)], capture_output=True, text=True)
            line = [ln for ln in out.stdout.splitlines() if ln.startswith("RESULT ")]
            if out.returncode or not line:
                print(out.stdout, out.stderr, file=sys.stderr)
                raise SystemExit(f"size {size} ({precision}) failed")
            rows.append(json.loads(line[0][7:]))
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    import torch

    main_keys = ["faces", "precision", "vertices", "field points", "CLIP images", "scene rebuilt every", "bare CLIP f+b (s)",
                 "iteration (s)", "ratio", "setup (s)", "1500 its (h)", "peak RSS (GB)", "speed probe before/after (s)"]
    print_table([{k: row[k] for k in main_keys} for row in rows],
                f"Stylize iteration vs bare CLIP ({args.clip}, {args.preset} preset, field budget {args.field_budget}, "
                f"CPU, {torch.get_num_threads()} threads; medians of {args.repeats})")
    part_keys = ["faces", "precision"] + [k for k in rows[0] if k not in main_keys]
    print_table([{k: row[k] for k in part_keys} for row in rows], "Breakdown of an instrumented iteration")


if __name__ == "__main__":
    main()
