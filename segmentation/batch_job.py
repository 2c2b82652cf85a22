"""The ``regions`` job kind of ``hl batch``: one highlight per region, then the graph cut.

A JOBS row with ``regions`` (``head;torso;legs``) becomes what

    hl-segment MESH --object OBJECT --regions head torso legs -o ROOT/<id>

writes: ``runs/<name>/`` (one ordinary run directory per region), then
``labels.npy``, ``labels.json``, ``segmentation.ply``, ``parts/`` and
``renders/`` from the graph cut with hl-segment's default settings. Each
region's run goes through :func:`hl.batch.highlight_job.highlight_into`, so
an interrupted job keeps its finished regions and continues the one that was
stopped from its checkpoint.

Registered in the entry-point group ``hl.batch_jobs`` (``regions =
"segmentation.batch_job:REGIONS"``): ``hl`` runs these jobs without
importing this package.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np

from hl.batch.kinds import JobKind, Work


def _check(job) -> None:
    from .segment import check_names

    check_names(job.regions, len(job.regions))


def _run(work: Work) -> None:
    from hl.batch.highlight_job import highlight_into
    from hl.mesh import load_mesh

    from .export import export_segmentation
    from .graph import CONVEX_WEIGHT
    from .regions import run_dirs_for
    from .segment import SMOOTHNESS, segment

    mesh = load_mesh(work.mesh)
    names = list(work.regions)
    (work.out / "runs").mkdir(exist_ok=True)
    dirs = run_dirs_for(work.out / "runs", names)
    columns = []
    for region, run_dir in zip(names, dirs):
        if work.stop_requested():
            raise KeyboardInterrupt  # between regions: the finished ones are kept
        config = copy.deepcopy(work.config)
        config.object, config.region = work.object, region
        columns.append(highlight_into(run_dir, mesh, work, config))
    P = np.stack(columns, axis=1).astype(np.float32)  # as hl-segment's highlight_classes returns them
    seg = segment(mesh.V, mesh.F, P, names=names, smoothness=SMOOTHNESS, none_label=False, min_part=0.0,
                  convex_weight=CONVEX_WEIGHT)
    sources = {n: str(Path(work.out_source) / "runs" / d.name) for n, d in zip(names, dirs)}
    export_segmentation(seg, work.out, render=True, up=work.config.up, sources=sources, mesh_path=work.mesh_source)


def _run_dirs(folder: Path) -> dict:
    """Region -> its run directory, from ``labels.json`` (finished) or the runs present (interrupted)."""
    folder = Path(folder)
    if (folder / "labels.json").is_file():
        sources = json.loads((folder / "labels.json").read_text()).get("sources", {})
        return {name: folder / "runs" / Path(path).name for name, path in sources.items()}
    runs = sorted(p for p in (folder / "runs").glob("*") if (p / "config.json").is_file())
    return {json.loads((p / "config.json").read_text())["region"]: p for p in runs}


def _summarize(folder: Path) -> dict:
    from hl.batch.highlight_job import run_summary

    per_region = {}
    for name, run_dir in _run_dirs(folder).items():
        if (run_dir / "run.json").is_file():
            per_region[name] = run_summary(run_dir)
    similarities = [s["similarity"] for s in per_region.values() if s["similarity"] is not None]
    summary = {"iterations": sum(s["iterations"] or 0 for s in per_region.values()),
               "similarity": sum(similarities) / len(similarities) if similarities else None,
               "region_share": None, "regions": per_region}
    if (Path(folder) / "labels.json").is_file():
        summary["area_share"] = json.loads((Path(folder) / "labels.json").read_text())["area_share"]
    return summary


def _probabilities(folder: Path) -> dict:
    return {name: np.load(run_dir / "probabilities.npy") for name, run_dir in _run_dirs(folder).items()}


def _labelling(folder: Path) -> tuple:
    folder = Path(folder)
    record = json.loads((folder / "labels.json").read_text())
    names = [record["labels"][str(k)] for k in range(len(record["labels"]))]
    return np.load(folder / "labels.npy"), np.load(folder / "vertex_labels.npy"), names


REGIONS = JobKind(
    name="regions",
    summary="several regions: one highlight each, then the graph cut, as hl-segment --regions writes",
    run=_run,
    summarize=_summarize,
    probabilities=_probabilities,
    check=_check,
    labelling=_labelling,
)
