"""The ``highlight`` job kind: one region, one ordinary run directory (what ``hl highlight`` writes).

The worker loads its local copy of the mesh and runs :func:`hl.highlight`
into its local folder exactly as ``hl highlight MESH --object O --region R
-o ROOT/<id>`` does, so on CPU the files are bit-identical to that command's
at the same seed and thread count (``log.csv`` and the checkpoint hold wall
times, which differ). ``run.json`` records where the mesh is on the
driver's machine, so ``hl highlight --resume ROOT/<id>`` works there too.

:func:`highlight_into` is shared with the ``regions`` kind
(``segmentation.batch_job``), which runs it once per region.
"""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np

from ..atomic import write_text_atomic
from .kinds import JobKind, Work

RUN_RECORD = "run.json"


def run_status(run_dir: Path) -> str | None:
    """``status`` of the run in ``run_dir`` (running, interrupted, complete), or None without a readable run.json."""
    try:
        return json.loads((Path(run_dir) / RUN_RECORD).read_text()).get("status")
    except (OSError, ValueError, AttributeError):
        return None


def point_run_at(run_dir: Path, mesh: str | Path) -> None:
    """Make ``run.json`` in ``run_dir`` name ``mesh`` as the run's input (same bytes, another machine's path)."""
    path = Path(run_dir) / RUN_RECORD
    record = json.loads(path.read_text())
    record["mesh"] = str(mesh)
    write_text_atomic(path, json.dumps(record, indent=2))  # the layout hl.run_dir writes


def highlight_into(run_dir: Path, mesh, work: Work, config) -> np.ndarray:
    """Leave a finished run of ``config`` in ``run_dir``; return its probabilities (n,) float32.

    A complete run already there is kept, an interrupted one continues from
    its checkpoint (:func:`hl.resume`), anything else is replaced by a fresh
    :func:`hl.highlight` of ``mesh`` (a :class:`hl.Mesh` loaded from ``work.mesh``).

    Raises
    ------
    hl.Interrupted
        When stopped; ``run_dir`` then holds the outputs so far and a checkpoint.
    """
    import hl
    from ..checkpoint import CHECKPOINT_FILE
    from ..probabilities import load_probabilities

    run_dir = Path(run_dir)
    status = run_status(run_dir)
    if status == "complete":
        return load_probabilities(run_dir / "probabilities.npy", mesh.n_vertices)
    resumable = status is not None and (run_dir / CHECKPOINT_FILE).is_file() and (run_dir / "config.json").is_file()
    try:
        if resumable:
            point_run_at(run_dir, work.mesh)  # resume checks the mesh's bytes against run.json's checksum
            result = hl.resume(run_dir, progress=False)
        else:
            if run_dir.exists():
                shutil.rmtree(run_dir)
            result = hl.highlight(mesh, config=config, run_dir=run_dir, progress=False)
    finally:
        if (run_dir / RUN_RECORD).is_file():
            point_run_at(run_dir, work.mesh_source)
    return np.asarray(result.probabilities, dtype=np.float32)


def _run(work: Work) -> None:
    from ..mesh import load_mesh

    highlight_into(work.out, load_mesh(work.mesh), work, work.config)


def loop_summary(run_dir: Path) -> dict:
    """``iterations`` done and the last logged ``similarity`` of any run of the shared loop; ``region_share`` None."""
    run_dir = Path(run_dir)
    record = json.loads((run_dir / RUN_RECORD).read_text())
    summary = {"iterations": record.get("iterations_done"), "similarity": None, "region_share": None}
    if (run_dir / "log.csv").is_file():
        with open(run_dir / "log.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        if rows:
            summary["similarity"] = float(rows[-1]["similarity"])
    return summary


def run_summary(run_dir: Path) -> dict:
    """``iterations``, final ``similarity`` and ``region_share`` (p >= threshold) of the run in ``run_dir``."""
    run_dir = Path(run_dir)
    summary = loop_summary(run_dir)
    if (run_dir / "probabilities.npy").is_file():
        threshold = json.loads((run_dir / "config.json").read_text()).get("threshold", 0.5)
        summary["region_share"] = float(np.mean(np.load(run_dir / "probabilities.npy") >= threshold))
    return summary


def _probabilities(run_dir: Path) -> dict:
    region = json.loads((Path(run_dir) / "config.json").read_text())["region"]
    return {region: np.load(Path(run_dir) / "probabilities.npy")}


HIGHLIGHT = JobKind(
    name="highlight",
    summary="one region: an ordinary run directory, as hl highlight writes",
    run=_run,
    summarize=run_summary,
    probabilities=_probabilities,
)
