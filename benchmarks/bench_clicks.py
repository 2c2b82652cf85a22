"""Refinement by clicks, measured without CLIP weights (the TargetGuidance way).

For each labelled mesh in ../shared/data/labelled (PSB Human: a segment of
annotator 0; L-PSB airplanes: the wings) a field is fitted through the
renderer (TargetGuidance) to a WRONG region, then corrected by simulated
clicks, one at a time, each saying what the truth is at its vertex ("in" or
"out"). After each click ``hl.refine`` continues from the previous result
with all clicks so far and the default settings. The table gives the vertex
IoU (p >= 0.5) to the true part after 0, 1, 3, 5 and 10 clicks, and the
seconds per click: of optimisation (the refinement's iterations) and of the
whole ``hl.refine`` call (preparing, optimising, the result).

Where the clicks go (``--protocol``):

``centre``    iSeg's protocol: the worst-misclassified vertex, the misclassified
              vertex farthest (geodesically, along edges) from every correctly
              classified one, i.e. the middle of the largest error region
``boundary``  any wrong vertex, nearest the true boundary first: the misclassified
              vertex closest (along edges) to a vertex of the other true label,
              i.e. just outside (or inside) the true part's edge, where a person
              often clicks and where a click that spreads blindly crosses the edge;
              a vertex clicked before and still wrong is passed over

Wrong starts (``--start``):

``neighbour``  the adjacent part that shares the longest boundary with the true part
``grown``      the true part dilated by a geodesic distance of 5% of the bounding-box diagonal
``shrunk``     the true part eroded by the same distance

Guidance during refinement (``--guidance``): ``run`` keeps the run's own
wrong TargetGuidance (what a CLIP run that got the region wrong would do:
the guidance keeps pulling to its belief; the clicks must win against it),
``none`` refines with the clicks and hold term alone.

    python benchmarks/bench_clicks.py --data human --start grown --limit 2
    python benchmarks/bench_clicks.py --data airplanes --start neighbour --limit 2 --guidance none
    python benchmarks/bench_clicks.py --data human --start grown --protocol boundary --limit 1

Each invocation prints one table (a case takes 3-5 minutes on a 2-core
CPU). For a matrix split over several invocations, ``--save DIR`` also
writes one JSON file per case, and ``--summary DIR`` prints the medians over
all saved cases, one row per data set and start:

    python benchmarks/bench_clicks.py --data human --start shrunk --skip 2 --limit 1 --save results/
    python benchmarks/bench_clicks.py --summary results/

``--cache DIR`` keeps each wrong start's fitted run (one run directory per
data set, start, mesh, fit length and thread count) and reuses it, so that
a second protocol or setting on the same cases costs the clicks only.
``--spread`` and ``--depth-slack`` set the two constants of a click's spread
(``hl.refine.neighbourhood``): ``--spread 3 --depth-slack 1.5`` gives the
version before stop 26.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from common import DATA, labelled_cases, print_table  # noqa: E402
from target_recovery import face_part_to_vertices  # noqa: E402

REPORT_AT = (1, 3, 5, 10)
STARTS = ("neighbour", "grown", "shrunk")
#: Dilation / erosion distance of the grown and shrunk starts, share of the bounding-box diagonal.
MARGIN = 0.05


def neighbour_part(F: np.ndarray, labels: np.ndarray, part: int) -> int:
    """The part that shares the most edges with ``part`` (faces sharing an edge, different labels)."""
    import trimesh

    adjacency = trimesh.graph.face_adjacency(F)
    a, b = labels[adjacency[:, 0]], labels[adjacency[:, 1]]
    other = np.concatenate([b[a == part], a[b == part]])
    other = other[other != part]
    return int(np.bincount(other).argmax())


def geodesic_from(V, F, sources: np.ndarray) -> np.ndarray:
    """(n,) distance along edges to the nearest of ``sources`` (bool (n,) mask)."""
    from scipy.sparse.csgraph import dijkstra

    from hl.refine.surface import edge_graph

    if not sources.any():
        return np.full(len(V), np.inf)
    return dijkstra(edge_graph(V, F), directed=False, indices=np.flatnonzero(sources), min_only=True)


def wrong_start(V, F, labels, part, truth, start: str) -> np.ndarray:
    """(n,) float32 target of the wrong region."""
    diagonal = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    if start == "neighbour":
        return face_part_to_vertices(F, labels == neighbour_part(F, labels, part), len(V))
    if start == "grown":
        return (geodesic_from(V, F, truth) <= MARGIN * diagonal).astype(np.float32)
    return (geodesic_from(V, F, ~truth) > MARGIN * diagonal).astype(np.float32)


def next_click(V, F, mask: np.ndarray, truth: np.ndarray, clicked=()) -> tuple[int, bool] | None:
    """iSeg's click: the misclassified vertex farthest from every correct one, and its true label.

    (``clicked`` is unused: iSeg's protocol as it is.)
    """
    wrong = mask != truth
    if not wrong.any():
        return None
    depth = geodesic_from(V, F, ~wrong)
    depth[~wrong] = -1
    vertex = int(np.argmax(depth))
    return vertex, bool(truth[vertex])


def next_boundary_click(V, F, mask: np.ndarray, truth: np.ndarray, clicked=()) -> tuple[int, bool] | None:
    """A person's click: the misclassified vertex nearest the true boundary, and its true label.

    A vertex clicked before and still wrong is passed over (a person clicks elsewhere rather than
    on the same spot again; the smooth field cannot always obey two opposite clicks on
    neighbouring vertices, and clicking there again changes nothing).
    """
    wrong = mask != truth
    wrong[np.asarray(list(clicked), np.int64)] = False
    if not wrong.any():
        return None
    to_other = np.where(truth, geodesic_from(V, F, ~truth), geodesic_from(V, F, truth))
    to_other[~wrong] = np.inf
    vertex = int(np.argmin(to_other))
    return vertex, bool(truth[vertex])


PROTOCOLS = {"centre": next_click, "boundary": next_boundary_click}


def iou(mask, truth) -> float:
    return float((mask & truth).sum() / max((mask | truth).sum(), 1))


def fit_wrong_start(mesh, wrong: np.ndarray, fit_iterations: int, threads: int = 0, cache: Path | None = None):
    """The field fitted to a wrong start (TargetGuidance), or the one kept in ``cache``.

    Returns
    -------
    (HighlightedMesh, source)
        The fit, and what ``hl.refine`` continues from: the run directory ``cache`` when there is one.
    """
    import hl
    from hl.guidance import TargetGuidance

    config = hl.preset("paper", object="object", region="part")  # the prompt is unused by TargetGuidance
    config.optim.iterations = fit_iterations
    config.optim.lr = 2e-3
    config.views.bank_size = 64
    config.views.primary_view = (0.0, 0.0)
    config.render.resolution = 128
    config.threads = threads  # the refinements inherit it
    if cache is not None and (cache / "probabilities.npy").is_file():  # the same wrong fit as before
        return hl.load_run(cache), cache  # (refine continues a run directory, not a loaded mesh)
    result = hl.highlight(mesh, config=config, guidance=TargetGuidance(wrong), progress=False, run_dir=cache)
    return result, result


def fit_cache(folder: Path, data: str, start: str, mesh_path: Path, fit_iterations: int, threads: int) -> Path:
    """The run directory in ``folder`` that keeps one wrong start's fit (``--cache``)."""
    return folder / f"{data}-{start}-{mesh_path.stem}-{fit_iterations}-threads{threads}"


def run_case(mesh, labels, part, start, guidance_choice, fit_iterations, options, protocol="centre", threads=0,
             cache: Path | None = None):
    import hl
    from hl.guidance import TargetGuidance

    truth = face_part_to_vertices(mesh.F, labels == part, mesh.n_vertices) > 0.5
    wrong = wrong_start(mesh.V, mesh.F, labels, part, truth, start)
    result, source = fit_wrong_start(mesh, wrong, fit_iterations, threads, cache)
    scores, seconds, optimising = {0: iou(result.mask, truth)}, [], []
    for k in range(1, max(REPORT_AT) + 1):
        earlier = result.field.meta.get("clicks") or {}
        click = PROTOCOLS[protocol](mesh.V, mesh.F, result.mask, truth,
                                    set(earlier.get("include", [])) | set(earlier.get("exclude", [])))
        if click is None:  # perfect already: later clicks change nothing
            scores[k] = scores[k - 1]
            continue
        vertex, inside = click
        guidance = TargetGuidance(wrong) if guidance_choice == "run" else "none"
        begin = time.perf_counter()
        result = source = hl.refine(source, include=[vertex] if inside else [], exclude=[] if inside else [vertex],
                                    guidance=guidance, progress=False, **options)
        seconds.append(time.perf_counter() - begin)
        optimising.append(sum(h["seconds"] for h in result.history))
        scores[k] = iou(result.mask, truth)
    clicks = result.field.meta["clicks"]
    obeyed = (result.probabilities[clicks["include"]] >= 0.5).sum() + (result.probabilities[clicks["exclude"]] < 0.5).sum()
    return truth, wrong, scores, seconds, optimising, int(obeyed), len(clicks["include"]) + len(clicks["exclude"])


def case_row(name, mesh, truth, wrong, scores, seconds, optimising, obeyed, total) -> dict:
    row = {"mesh": name, "vertices": mesh.n_vertices, "part share": float(truth.mean()),
           "wrong region IoU": iou(wrong > 0.5, truth)}
    row.update({click_label(k): scores[k] for k in (0,) + REPORT_AT})
    row["clicks obeyed"] = f"{obeyed}/{total}"
    row["s optimising per click"] = float(np.median(optimising)) if optimising else 0.0
    row["s per click"] = float(np.median(seconds)) if seconds else 0.0
    return row


def click_label(k: int) -> str:
    return f"{k} click{'s' if k != 1 else ''}"


def median_row(rows: list[dict], label: str) -> dict:
    """Medians of the numeric columns of ``rows``; clicks obeyed summed."""
    row = {key: (float(np.median([r[key] for r in rows])) if isinstance(rows[0][key], (int, float)) else label)
           for key in rows[0]}
    row["clicks obeyed"] = f"{sum(int(r['clicks obeyed'].split('/')[0]) for r in rows)}/" \
                           f"{sum(int(r['clicks obeyed'].split('/')[1]) for r in rows)}"
    return row


def summary(folder: Path) -> None:
    """One row of medians per (data set, start, protocol, guidance, settings) over the cases saved in ``folder``."""
    groups: dict[tuple, list[dict]] = {}
    curves: dict[tuple, list[list]] = {}
    for path in sorted(folder.glob("*.json")):
        saved = json.loads(path.read_text())
        setting = {"protocol": "centre", **saved["setting"]}  # saved before protocols existed: iSeg's
        key = tuple((k, str(v)) for k, v in setting.items())
        groups.setdefault(key, []).append(saved["row"])
        if "curve" in saved:
            curves.setdefault(key, []).append(saved["curve"])
    if not groups:
        raise SystemExit(f"no saved cases in {folder}")
    table = []
    for setting, rows in sorted(groups.items()):
        row = dict(setting)
        row["cases"] = len(rows)
        median = median_row(rows, "median")
        row.update({k: median[k] for k in ["vertices", "wrong region IoU"] + [click_label(k) for k in (0,) + REPORT_AT]})
        row["clicks obeyed"] = median["clicks obeyed"]
        for key in ("s optimising per click", "s per click"):
            if key in median:
                row[key] = median[key]
        row["mean gain after 5"] = float(np.mean([r[click_label(5)] - r[click_label(0)] for r in rows]))
        if len(curves.get(setting, [])) == len(rows):  # the mean IoU after each click: did it rise every time?
            mean = np.mean(curves[setting], axis=0)
            row["mean rose every click"] = "yes" if np.all(np.diff(mean) > 0) else \
                "no (click " + ", ".join(str(k + 1) for k in np.flatnonzero(np.diff(mean) <= 0)) + ")"
        table.append(row)
    print_table(table, f"Median vertex IoU to the true part after k clicks, over the cases in {folder}")


def set_spread(spread: float | None, depth_slack: float | None) -> None:
    """Set the spread's constants (``hl.refine.neighbourhood``; not options of ``hl.refine``); None keeps one."""
    import hl.refine.neighbourhood as neighbourhood

    if depth_slack is not None:
        if not depth_slack > 1:
            raise SystemExit("--depth-slack must be > 1")
        neighbourhood.DEPTH_SLACK = depth_slack
    if spread is not None:
        if not spread > 0:
            raise SystemExit("--spread must be > 0")
        neighbourhood.SPREAD = spread


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", choices=("human", "airplanes"), default="human")
    parser.add_argument("--start", choices=STARTS, default="neighbour")
    parser.add_argument("--protocol", choices=sorted(PROTOCOLS), default="centre",
                        help="where each click goes (default centre: iSeg's)")
    parser.add_argument("--guidance", choices=("run", "none"), default="run")
    parser.add_argument("--limit", type=int, default=2, help="meshes (default 2)")
    parser.add_argument("--skip", type=int, default=0, help="skip this many meshes first")
    parser.add_argument("--fit-iterations", type=int, default=300)
    parser.add_argument("--iterations", type=int, default=None,
                        help="guided refinement iterations per click (default: hl.refine's)")
    parser.add_argument("--click-iterations", type=int, default=None,
                        help="click-only refinement iterations per click (default: hl.refine's)")
    parser.add_argument("--reach", type=float, default=None, help="farthest a click spreads (default: hl.refine's)")
    parser.add_argument("--depth-slack", type=float, default=None,
                        help="how much deeper than a click it spreads, > 1 (default: hl.refine.neighbourhood's)")
    parser.add_argument("--spread", type=float, default=None,
                        help="how far along the surface a click reaches, in times its depth, > 0 "
                             "(default: hl.refine.neighbourhood's)")
    parser.add_argument("--threads", type=int, default=0,
                        help="torch CPU threads (default 0: torch's choice); on a crowded machine 1 wastes less")
    parser.add_argument("--save", type=Path, metavar="DIR", help="also write each case's row to DIR as JSON")
    parser.add_argument("--cache", type=Path, metavar="DIR",
                        help="keep each wrong start's fitted run in DIR and reuse it (the fit is most of a case's time)")
    parser.add_argument("--summary", type=Path, metavar="DIR", help="print the medians of the cases saved in DIR")
    args = parser.parse_args()
    if args.summary is not None:
        return summary(args.summary)
    if not DATA.exists():
        raise SystemExit(f"no labelled data at {DATA}")
    import hl

    logging.getLogger("hl").setLevel(logging.ERROR)
    set_spread(args.spread, args.depth_slack)
    options = {name: getattr(args, name) for name in ("iterations", "click_iterations", "reach")
               if getattr(args, name) is not None}
    setting = {"data": args.data, "start": args.start, "protocol": args.protocol, "guidance": args.guidance,
               **{name: options.get(name, "default") for name in ("iterations", "click_iterations", "reach")}}
    for name in ("spread", "depth_slack"):
        if getattr(args, name) is not None:
            setting[name] = getattr(args, name)
    rows = []
    for name, path, labels, part in list(labelled_cases(args.data))[args.skip:args.skip + args.limit]:
        mesh = hl.load_mesh(path)
        cache = None if args.cache is None else fit_cache(args.cache, args.data, args.start, path, args.fit_iterations,
                                                           args.threads)
        results = run_case(mesh, labels, part, args.start, args.guidance, args.fit_iterations, options,
                           args.protocol, args.threads, cache)
        rows.append(case_row(name, mesh, *results))
        scores = results[2]
        print(f"{name}: " + ", ".join(f"{k} {v:.3f}" for k, v in scores.items()), file=sys.stderr, flush=True)
        if args.save is not None:
            from hl.atomic import write_text_atomic

            args.save.mkdir(parents=True, exist_ok=True)
            stem = "-".join(str(v) for v in setting.values()) + f"-{path.stem}"
            curve = [scores[k] for k in range(max(REPORT_AT) + 1)]
            write_text_atomic(args.save / f"{stem}.json", json.dumps({"setting": setting, "row": rows[-1],
                                                                       "curve": curve}))
    print_table(rows + [median_row(rows, "median")],
                f"Vertex IoU to the true part after k clicks ({args.data}, start: {args.start}, protocol: {args.protocol}, "
                f"guidance: {args.guidance}, per click: {setting['click_iterations']} click-only and "
                f"{setting['iterations']} guided iterations, reach {setting['reach']})")


if __name__ == "__main__":
    main()
