#!/usr/bin/env python
"""Score segmentations against ground truth, and calibrate the graph cut.

Two uses:

1. **Calibration** (default). Until real CLIP weights can be had here, the
   graph cut is calibrated on class probabilities made from ground-truth
   labels and degraded in known ways, and scored against the ground truth:

   ``clean``    per-vertex share of incident face area in each class (exact maps)
   ``blur``     each class map diffused over the surface (implicit heat step,
                kernel width 5% of sqrt(surface area))
   ``flip20`` / ``flip40``  20% / 40% of the vertices of each class map flipped (p -> 1 - p)
   ``missing``  one class's map zeroed on the half of its region nearest a random point
   ``mixed``    blur (3%) + 20% flips + a partly missing class

   For each mesh and degradation it prints argmax vs graph cut, per mesh and
   as means, for one λ, and a sweep over λ.

   * L-PSB airplanes (named labels: body, wing, stabilizer, rudder, engine):
     area-weighted per-class IoU, mIoU.
   * PSB Human / Vase (unnamed segments; probabilities from annotator 0's
     segmentation): Rand index (Chen et al. 2009; they print 1 - RI) and
     Hungarian-matched mIoU, both averaged over all annotators.

2. **Scoring** a labelling: ``--score labels.npy --mesh MESH [--gt GT]``
   (``--gt`` a ``.face_labels.txt``/``.seg`` file or a folder of annotators'
   ``.seg[.gz]`` files; found automatically for the shared data layout).
   With ``--labels-json`` (an ``hl-segment`` output) and named ground truth,
   classes are matched by name and per-class IoU is printed.

Usage::

    python benchmarks/eval_segmentation.py                       # calibration tables
    python benchmarks/eval_segmentation.py --smoothness 0.05 --sweep 0 0.01 0.02 0.05 0.1 0.2
    python benchmarks/eval_segmentation.py --score out/labels.npy --mesh ../shared/data/labelled/airplanes/model61.off \\
        --labels-json out/labels.json

Needs ../shared/data/labelled (skips with a message when it is absent).
"""

from __future__ import annotations

import argparse
import gzip
import json
import logging
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "labelled"
DEGRADATIONS = ("clean", "blur", "flip20", "flip40", "missing", "mixed")


@dataclass
class Item:
    name: str
    V: np.ndarray
    F: np.ndarray
    gts: list                      # one or more (m,) int64 ground-truth labellings
    class_names: list | None = None  # named labels (airplanes), else None
    cache: dict = field(default_factory=dict)

    @property
    def area(self) -> np.ndarray:
        if "area" not in self.cache:
            tri = self.V[self.F]
            self.cache["area"] = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        return self.cache["area"]


# ----------------------------------------------------------------------------- data
def _read_seg(path: Path) -> np.ndarray:
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt") as f:
        return np.array([int(float(x)) for x in f.read().split()], dtype=np.int64)


def _load(path: Path):
    from hl.mesh import load_mesh

    mesh = load_mesh(path)
    return mesh.V, mesh.F


def load_airplanes(folder: Path) -> list:
    names_map = json.loads((folder / "label_names.json").read_text())
    class_names = [names_map[str(k)].replace("airplane_", "") for k in range(len(names_map))]
    items = []
    for off in sorted(folder.glob("model*.off"), key=lambda p: int(p.stem[5:])):
        V, F = _load(off)
        gt = _read_seg(off.with_suffix(".face_labels.txt"))
        if len(gt) != len(F):
            raise SystemExit(f"{off}: {len(gt)} labels for {len(F)} faces")
        items.append(Item(f"airplane/{off.stem}", V, F, [gt], class_names))
    return items


def load_psb(folder: Path, category: str) -> list:
    items = []
    base = folder / category
    for off in sorted(base.glob("*.off"), key=lambda p: int(p.stem)):
        V, F = _load(off)
        seg_dir = base / "seg_benchmark_human" / off.stem
        gts = [_read_seg(p) for p in sorted(seg_dir.glob("*.seg*"), key=lambda p: int(p.name.split("_")[1].split(".")[0]))]
        gts = [g for g in gts if len(g) == len(F)]
        if gts:
            items.append(Item(f"{category.lower()}/{off.stem}", V, F, gts))
    return items


# ----------------------------------------------------------------------------- degradations
def clean_probabilities(V, F, labels, area, K) -> np.ndarray:
    """(n, K): per vertex, the share of its incident faces' area in each class."""
    from scipy.sparse import coo_matrix

    n = len(V)
    rows = F.ravel()
    cols = np.repeat(labels, 3)
    w = np.repeat(np.maximum(area, 1e-300), 3)
    P = coo_matrix((w, (rows, cols)), shape=(n, K)).toarray()
    total = P.sum(axis=1, keepdims=True)
    return np.where(total > 0, P / np.where(total > 0, total, 1), 0.0)


def blur(item: Item, P: np.ndarray, width: float) -> np.ndarray:
    """Implicit heat step (M + t L) X = M P with kernel width ``width * sqrt(area)``."""
    import igl
    from scipy.sparse.linalg import splu

    key = ("blur", width)
    if key not in item.cache:
        L = -igl.cotmatrix(item.V, item.F)
        M = igl.massmatrix(item.V, item.F, igl.MASSMATRIX_TYPE_VORONOI)
        sigma = width * np.sqrt(item.area.sum())
        item.cache[key] = (splu((M + 0.5 * sigma**2 * L).tocsc()), M)
    lu, M = item.cache[key]
    return np.clip(lu.solve(np.asarray(M @ P)), 0.0, 1.0)


def flip(P: np.ndarray, rate: float, rng) -> np.ndarray:
    P = P.copy()
    mask = rng.random(P.shape) < rate
    P[mask] = 1.0 - P[mask]
    return P


def remove_part(item: Item, P: np.ndarray, labels: np.ndarray, rng) -> np.ndarray:
    """Zero one class's map on the half of its region nearest a random vertex of that region."""
    P = P.copy()
    share = np.bincount(labels, weights=item.area, minlength=P.shape[1]) / item.area.sum()
    candidates = np.flatnonzero(share > 0.02)
    c = int(rng.choice(candidates))
    region = np.flatnonzero(P[:, c] > 0.5)
    seed = item.V[rng.choice(region)]
    d = np.linalg.norm(item.V[region] - seed, axis=1)
    P[region[d <= np.median(d)], c] = 0.0
    return P


def degrade(item: Item, kind: str, seed: int = 0) -> np.ndarray:
    """(n, K) float32 class probabilities from ``item.gts[0]``, degraded as ``kind``."""
    rng = np.random.default_rng(seed)
    labels = item.gts[0]
    K = int(labels.max()) + 1 if item.class_names is None else len(item.class_names)
    P = clean_probabilities(item.V, item.F, labels, item.area, K)
    if kind == "clean":
        pass
    elif kind == "blur":
        P = blur(item, P, 0.05)
    elif kind.startswith("flip"):
        P = flip(P, int(kind[4:]) / 100, rng)
    elif kind == "missing":
        P = remove_part(item, P, labels, rng)
    elif kind == "mixed":
        P = remove_part(item, flip(blur(item, P, 0.03), 0.2, rng), labels, rng)
    else:
        raise ValueError(kind)
    return P.astype(np.float32)


# ----------------------------------------------------------------------------- scoring
def scores(item: Item, pred: np.ndarray) -> dict:
    from segmentation.metrics import hungarian_miou, mean_iou, rand_index

    if item.class_names is not None:
        return {"mIoU": mean_iou(pred, item.gts[0], len(item.class_names), item.area)}
    return {"RI": float(np.mean([rand_index(pred, g) for g in item.gts])),
            "mIoU(H)": float(np.mean([hungarian_miou(pred, g, item.area) for g in item.gts]))}


def calibrate(items: list, degradations, lambdas, default: float, min_part: float) -> dict:
    """results[(item, degradation)] = {"argmax": scores, λ: scores, ...}."""
    from segmentation import face_graph, segment

    results = {}
    seconds = []
    for item in items:
        graph = face_graph(item.V, item.F)
        for d_i, kind in enumerate(degradations):
            P = degrade(item, kind, seed=1000 + d_i)
            row = {}
            for lam in sorted(set(lambdas) | {default}):
                seg = segment(item.V, item.F, P, smoothness=lam, graph=graph, min_part=min_part)
                seconds.append(seg.seconds)
                if "argmax" not in row:
                    row["argmax"] = scores(item, seg.argmax)
                row[lam] = scores(item, seg.labels)
                row[("cycles", lam)] = seg.cycles
            results[(item.name, kind)] = row
    results["_seconds"] = seconds
    return results


def _fmt(x: float) -> str:
    return f"{x:.3f}"


def print_tables(title: str, items: list, results: dict, degradations, lambdas, default: float, metrics) -> None:
    names = [it.name for it in items]
    for metric in metrics:
        print(f"\n## {title}: {metric}, argmax -> graph cut (λ = {default:g}), per mesh")
        header = f"{'mesh':<18}" + "".join(f"{k:>17}" for k in degradations)
        print(header)
        means = {k: ([], []) for k in degradations}
        for name in names:
            line = f"{name:<18}"
            for k in degradations:
                row = results[(name, k)]
                a, g = row["argmax"][metric], row[default][metric]
                means[k][0].append(a)
                means[k][1].append(g)
                line += f"{_fmt(a):>8} -> {_fmt(g):<5}"
            print(line)
        line = f"{'mean':<18}"
        for k in degradations:
            line += f"{_fmt(np.mean(means[k][0])):>8} -> {_fmt(np.mean(means[k][1])):<5}"
        print(line)

        print(f"\n## {title}: mean {metric} over {len(names)} meshes, by λ (argmax = λ-independent baseline)")
        lam_list = sorted(set(lambdas) | {default})
        print(f"{'degradation':<12}{'argmax':>8}" + "".join(f"{'λ=' + format(l, 'g'):>9}" for l in lam_list))
        for k in degradations:
            base = np.mean([results[(n, k)]["argmax"][metric] for n in names])
            vals = [np.mean([results[(n, k)][l][metric] for n in names]) for l in lam_list]
            print(f"{k:<12}{_fmt(base):>8}" + "".join(f"{_fmt(v):>9}" for v in vals))


# ----------------------------------------------------------------------------- scoring mode
def score_file(args) -> int:
    from segmentation.metrics import hungarian_miou, per_class_iou, rand_index

    V, F = _load(Path(args.mesh))
    pred = np.load(args.score, allow_pickle=False).astype(np.int64)
    if pred.shape != (len(F),):
        raise SystemExit(f"{args.score}: {pred.shape} labels for {len(F)} faces")
    mesh = Path(args.mesh)
    gt_path = Path(args.gt) if args.gt else None
    if gt_path is None:
        for candidate in (mesh.with_suffix(".face_labels.txt"), mesh.parent / "seg_benchmark_human" / mesh.stem):
            if candidate.exists():
                gt_path = candidate
                break
    if gt_path is None:
        raise SystemExit("no ground truth found; pass --gt")
    gts = ([_read_seg(p) for p in sorted(gt_path.glob("*.seg*"))] if gt_path.is_dir() else [_read_seg(gt_path)])
    item = Item(mesh.stem, V, F, gts)
    names_file = gt_path.parent / "label_names.json" if gt_path.is_file() else None
    if args.labels_json and names_file is not None and names_file.is_file():
        gt_names = {int(k): v.replace("airplane_", "") for k, v in json.loads(names_file.read_text()).items()}
        pred_names = {int(k): v for k, v in json.loads(Path(args.labels_json).read_text())["labels"].items()}
        to_gt = {k: next((g for g, gn in gt_names.items() if gn == n or f"airplane_{n}" == gn or n in gn), -1)
                 for k, n in pred_names.items()}
        mapped = np.array([to_gt.get(int(l), -1) for l in range(max(pred_names) + 1)])[pred]
        K = len(gt_names)
        iou = per_class_iou(np.where(mapped < 0, K, mapped), gts[0], K + 1, item.area)[:K]
        print(f"{'class':<12}{'IoU':>7}")
        for g, name in gt_names.items():
            print(f"{name:<12}{iou[g]:>7.3f}")
        print(f"{'mIoU':<12}{np.nanmean(iou):>7.3f}")
    ri = [rand_index(pred, g) for g in gts]
    hm = [hungarian_miou(pred, g, item.area) for g in gts]
    print(f"Rand index {np.mean(ri):.4f} (1 - RI = {1 - np.mean(ri):.4f}), Hungarian mIoU {np.mean(hm):.4f}, "
          f"over {len(gts)} ground-truth labelling(s)")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="the labelled data folder")
    parser.add_argument("--smoothness", type=float, default=None, help="λ of the per-mesh table (default: the package's)")
    parser.add_argument("--sweep", type=float, nargs="*", default=[0.01, 0.02, 0.05, 0.1, 0.2], help="λ values to sweep")
    parser.add_argument("--min-part", type=float, default=0.0, help="clean-up threshold (share of area)")
    parser.add_argument("--datasets", nargs="*", default=["airplanes", "Human", "Vase"])
    parser.add_argument("--degradations", nargs="*", default=list(DEGRADATIONS), choices=DEGRADATIONS)
    parser.add_argument("--limit", type=int, default=None, help="at most this many meshes per dataset")
    parser.add_argument("--score", help="score this labels.npy instead of calibrating")
    parser.add_argument("--mesh", help="with --score: the mesh it labels")
    parser.add_argument("--gt", help="with --score: ground truth file or folder of annotators")
    parser.add_argument("--labels-json", help="with --score: hl-segment's labels.json, to match classes by name")
    args = parser.parse_args(argv)
    logging.getLogger("hl").setLevel(logging.ERROR)

    if args.score:
        if not args.mesh:
            parser.error("--score needs --mesh")
        return score_file(args)

    from segmentation import SMOOTHNESS

    default = SMOOTHNESS if args.smoothness is None else args.smoothness
    if not args.data.is_dir():
        print(f"skipped: {args.data} not found (the labelled meshes live outside the repository)")
        return 0
    t0 = time.perf_counter()
    for dataset in args.datasets:
        if dataset == "airplanes":
            items, metrics, title = load_airplanes(args.data / "airplanes"), ["mIoU"], "L-PSB airplanes (named)"
        else:
            items, metrics = load_psb(args.data / "psb", dataset), ["RI", "mIoU(H)"]
            title = f"PSB {dataset} (unnamed, {sum(len(i.gts) for i in items)} annotations)"
        items = items[: args.limit] if args.limit else items
        if not items:
            print(f"skipped {dataset}: no meshes")
            continue
        results = calibrate(items, args.degradations, args.sweep, default, args.min_part)
        sec = results.pop("_seconds")
        print_tables(title, items, results, args.degradations, args.sweep, default, metrics)
        print(f"({len(items)} meshes, {np.mean([len(i.F) for i in items]):.0f} faces on average; "
              f"graph cut {np.mean(sec) * 1000:.0f} ms mean, {np.max(sec) * 1000:.0f} ms max)")
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
