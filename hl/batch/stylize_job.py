"""The ``stylize`` job kind: one ordinary stylize run directory (what ``hl stylize`` writes).

A JOBS row with ``prompt`` (and optionally ``within``: a highlight run
directory of the same mesh, or a probabilities ``.npy``) runs
:func:`hl.stylize` into the job's folder as ``hl stylize MESH --prompt P
[--within W] -o ROOT/<id>`` does, with the command line's (and the row's)
``clip``, ``seed``, ``iterations``, ``up``, ``primary_view``, device,
precision and threads; the row's ``preset`` is the stylize preset
(``paper`` or ``fast``). The region is checked against the mesh in the
driver and travels to the worker as the bytes of its probabilities (no
shared file system). ``run.json`` records where the mesh is on the
driver's machine, so ``hl stylize --resume ROOT/<id>`` works there too.
"""

from __future__ import annotations

import hashlib
import io
import shutil
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import InputError
from .highlight_job import RUN_RECORD, loop_summary, point_run_at, run_status
from .kinds import JobKind, Work

#: Name of the region's probabilities among a job's files.
WITHIN_FILE = "within.npy"


#: What a run directory's region is read from besides the mesh (see :func:`hl.stylize.within.run_probabilities`).
_RUN_REGION_FILES = ("run.json", "probabilities.npy", "highlight.ply")


def _stamps(*paths: Path) -> tuple:
    """(path, size, mtime, inode) of each file, (path,) where there is none: a change means read it again."""
    out = []
    for path in paths:
        try:
            st = path.stat()
            out.append((str(path), st.st_size, st.st_mtime_ns, st.st_ino))
        except OSError:
            out.append((str(path),))
    return tuple(out)


def _region_key(job) -> tuple | None:
    """The job's mesh and region files with their stamps, or None (no ``within``)."""
    within = job.extra.get("within")
    if within is None:
        return None
    within = Path(within)
    read = [within / name for name in _RUN_REGION_FILES] if within.is_dir() else [within]
    return str(job.mesh), str(within), _stamps(Path(job.mesh), *read)


# The driver asks for a job's region three times (checking the row, the job's identity, its payload)
# and a batch's rows often share a mesh or a region: each is read once while its files stay the same.
@lru_cache(maxsize=1)
def _mesh(path: str, stamps: tuple):
    from ..mesh import load_mesh

    return load_mesh(path, report=False)  # its notes go to the job's log, from the worker's own read


@lru_cache(maxsize=8)
def _region_file(mesh: str, within: str, stamps: tuple) -> bytes:
    """The region's p (n,) float32 as ``.npy`` bytes, checked against the mesh (a foreign run is refused)."""
    from ..stylize.within import resolve_within

    p, _ = resolve_within(Path(within), _mesh(mesh, stamps[:1]))
    buffer = io.BytesIO()
    np.save(buffer, p, allow_pickle=False)
    return buffer.getvalue()


@lru_cache(maxsize=None)
def _region_sha256(mesh: str, within: str, stamps: tuple) -> str:
    """Hex SHA-256 of :func:`_region_file`'s bytes (kept for every region: a job's identity needs only this)."""
    return hashlib.sha256(_region_file(mesh, within, stamps)).hexdigest()


def _check(job) -> None:
    from ..stylize.config import STYLE_PRESETS

    if job.extra.get("preset") not in STYLE_PRESETS:
        raise InputError(f"preset '{job.extra.get('preset')}': a stylize job's preset is one of "
                         f"{', '.join(STYLE_PRESETS)}")
    _files_sha256(job)


def _files(job) -> dict:
    key = _region_key(job)
    return {} if key is None else {WITHIN_FILE: _region_file(*key)}


def _files_sha256(job) -> dict:
    key = _region_key(job)
    return {} if key is None else {WITHIN_FILE: _region_sha256(*key)}


def style_config(work: Work):
    """The :class:`~hl.stylize.config.StyleConfig` of a job: its preset, prompt, and the shared options."""
    from ..stylize.config import style_preset

    h, extra = work.config, work.extra
    config = style_preset(extra.get("preset") or "paper", prompt=extra["prompt"], clip=h.clip, device=h.device,
                          precision=h.precision, threads=h.threads, up=h.up)
    config.optim.seed = h.optim.seed
    config.views.primary_view = h.views.primary_view
    if extra.get("iterations") is not None:
        config.optim.iterations = int(extra["iterations"])
    if extra.get("within") is not None:
        config.within.source = f"probabilities of {extra['within']}"
    return config.validate()


def _run(work: Work) -> None:
    import hl
    from ..checkpoint import CHECKPOINT_FILE
    from ..mesh import load_mesh

    run_dir = Path(work.out)
    status = run_status(run_dir)
    if status == "complete":
        return
    resumable = status is not None and (run_dir / CHECKPOINT_FILE).is_file() and (run_dir / "config.json").is_file()
    try:
        if resumable:
            point_run_at(run_dir, work.mesh)  # resume checks the mesh's bytes against run.json's checksum
            hl.stylize.resume(run_dir, progress=False)
        else:
            if run_dir.exists():
                shutil.rmtree(run_dir)
            within = None
            if WITHIN_FILE in work.extra_files:
                within = np.load(io.BytesIO(work.extra_files[WITHIN_FILE]), allow_pickle=False)
            hl.stylize(load_mesh(work.mesh), within=within, config=style_config(work), run_dir=run_dir,
                       progress=False)
    finally:
        if (run_dir / RUN_RECORD).is_file():
            point_run_at(run_dir, work.mesh_source)


def _summary(run_dir: Path) -> dict:
    """``iterations``, final ``similarity`` (CLIP's mean over the loss's terms), no region share, and the
    largest displacement as a share of the bounding-box diagonal."""
    run_dir = Path(run_dir)
    summary = loop_summary(run_dir)
    if (run_dir / "displacement.npy").is_file() and (run_dir / "styled.ply").is_file():
        from ..mesh import load_mesh

        V = load_mesh(run_dir / "styled.ply", report=False).V  # the input's notes, said in the job's log
        diag = float(np.linalg.norm(np.ptp(V, axis=0)))
        d = np.load(run_dir / "displacement.npy")
        summary["max_displacement"] = float(np.abs(d).max() / diag) if diag > 0 and len(d) else 0.0
    return summary


STYLIZE = JobKind(
    name="stylize",
    summary="one prompt (optionally within a region): an ordinary stylize run directory, as hl stylize writes",
    run=_run,
    summarize=_summary,
    probabilities=lambda run_dir: {},
    check=_check,
    files=_files,
    files_sha256=_files_sha256,
    file_settings=("within",),
)
