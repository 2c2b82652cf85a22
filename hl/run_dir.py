"""Run directories: everything an optimisation run writes, and reading it back.

Every optimisation (``hl highlight``, ``hl refine``, ``hl stylize``) writes an
ordinary run directory with the same record (``config.json``, ``run.json``
with its ``kind``, ``checkpoint.safetensors``, ``log.csv``, ``loss.png``,
``renders/``); what differs is the result files. The shared part lives here:
preparing the folder (:func:`prepare_run_dir`), recording the start
(:func:`write_run_start`), reading it back for ``--resume``
(:func:`read_run_start`), the log and the loss figure, the status update
(:func:`finish_record`). A highlight run holds::

    RUN_DIR/
      probabilities.npy        float32 (n,), input vertex order, in [0, 1]
      highlight.ply            input geometry, vertex colours (p >= threshold), float property "highlight" = p
      field.safetensors        the field's weights ...
      field.json               ... its normaliser, prompt and classes (load with HighlightField.load)
      renders/final.png        views of the final highlight, captioned with prompt, share and threshold
      renders/progress.png     the highlight at several iterations
      loss.png                 CLIP similarity (or target loss) over iterations
      log.csv                  one row per iteration
      config.json              the fully resolved HighlightConfig
      run.json                 kind, input mesh (path, sha256), status, iterations done, versions
      checkpoint.safetensors   resumable optimisation state

A stylize run's result files are listed in :mod:`hl.stylize.outputs`.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import logging
import math
import os
import platform
from importlib import metadata
from pathlib import Path

import numpy as np

from .atomic import check_output_dir, check_writable_dir, make_dirs, write_text_atomic
from .checkpoint import CHECKPOINT_FILE, read_checkpoint_meta
from .config import config_from_dict
from .errors import InputError
from .field import HighlightField
from .highlighted_mesh import (GRAY, HIGHLIGHT, HighlightedMesh, highlight_colors, highlighted_share, write_mesh,
                               PLY_PROPERTY)
from .mesh import load_mesh
from .probabilities import load_probabilities, save_probabilities
from .render import new_figure, render_views, save_figure, tile

RUN_FILES = ("probabilities.npy", "highlight.ply", "field.safetensors", "field.json", "config.json", "run.json")
#: Every file a run writes (relative to the run directory); ``--overwrite`` removes exactly these.
OUTPUT_FILES = RUN_FILES + ("checkpoint.safetensors", "log.csv", "loss.png", "renders/final.png",
                            "renders/progress.png")
#: ``run.json``'s ``kind`` of each optimisation (a record without one is a highlight, as written before kinds).
KINDS = ("highlight", "stylize")
#: Distributions whose versions ``run.json`` records: the same seed repeats bit for bit only under the same ones.
VERSIONED = ("torch", "open_clip_torch", "numpy")

log = logging.getLogger("hl")


def prepare_run_dir(run_dir: str | os.PathLike, overwrite: bool = False, create: bool = True) -> Path:
    """Check (and with ``create``, make) ``run_dir``; refuse a non-empty one unless ``overwrite``.

    With ``create=False`` nothing is touched: the checks run before any
    input is loaded, and the folder is made only once everything loaded.
    Missing parent folders are fine (``runs/cow-hat`` on a fresh checkout):
    they are created with the run directory.
    """
    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise InputError(f"{run_dir}: exists and is not a directory")
    if run_dir.is_dir():
        try:
            non_empty = any(run_dir.iterdir())
        except OSError as exc:
            raise InputError(f"{run_dir}: cannot read this folder ({exc.strerror})") from None
        if non_empty and not overwrite:
            raise InputError(f"{run_dir}: run directory is not empty (pass --overwrite to replace it, "
                             f"or --resume {run_dir} to continue it)")
        check_writable_dir(run_dir)
    else:
        check_output_dir(run_dir)
    if create:
        make_dirs(run_dir)
    return run_dir


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _check_not_an_output(run_dir: Path, mesh: Path | None, outputs=OUTPUT_FILES) -> None:
    """An input file is never overwritten: refuse a mesh that this run would write over."""
    if mesh is None:
        return
    mesh = Path(mesh).resolve()
    for name in outputs:
        if (run_dir / name).resolve() == mesh:
            raise InputError(f"{mesh}: the input mesh is one of the files the run directory {run_dir} gets "
                             f"written over; copy it elsewhere or choose another run directory")


def software_versions() -> dict:
    """{"python", "hl", and each of :data:`VERSIONED`: version string, or None where not installed}."""
    from . import __version__

    versions = {"python": platform.python_version(), "hl": __version__}
    for name in VERSIONED:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def _warn_if_versions_changed(run_dir: Path, record: dict) -> None:
    """One warning line when a run continues under other software than it started with."""
    started = record.get("versions")
    if not isinstance(started, dict):
        return  # written before run.json recorded versions
    now = software_versions()
    changed = [f"{name} {started.get(name)} -> {now[name]}" for name in now
               if name in started and started[name] != now[name]]
    if changed:
        log.warning("%s started under other software (%s): the result will not repeat an uninterrupted run "
                    "bit for bit", run_dir, ", ".join(changed))


def write_run_start(run_dir: str | os.PathLike, highlighter, extra: dict | None = None, kind: str = "highlight",
                    outputs=OUTPUT_FILES) -> None:
    """Record the resolved config and the input mesh before optimising (what ``--resume`` needs).

    ``highlighter`` is the optimiser object (a :class:`~hl.highlighter.Highlighter`
    or :class:`~hl.stylize.stylizer.Stylizer`: its ``config`` dataclass and
    ``mesh``). Outputs of an earlier run in ``run_dir`` (``outputs``, there
    only with ``--overwrite``) are removed first, so that no stale checkpoint
    or result can be mistaken for this run's. ``extra`` (JSON-ready) is added
    to ``run.json``, e.g. a refined run's ``refined_from`` and ``clicks``.
    """
    run_dir = Path(run_dir)
    source = highlighter.mesh.source
    _check_not_an_output(run_dir, source, outputs)
    run_dir.mkdir(exist_ok=True)
    for name in outputs:
        stale = run_dir / name
        if stale.is_file() or stale.is_symlink():
            stale.unlink()
    write_text_atomic(run_dir / "config.json", json.dumps(dataclasses.asdict(highlighter.config), indent=2))
    record = {"kind": kind, "mesh": str(Path(source).resolve()) if source else None,
              "mesh_sha256": _sha256(Path(source)) if source else None,
              "n_vertices": highlighter.mesh.n_vertices, "n_faces": highlighter.mesh.n_faces,
              "status": "running", "iterations_done": 0, "versions": software_versions(), **(extra or {})}
    write_text_atomic(run_dir / "run.json", json.dumps(record, indent=2))


def _read_json(path: Path, what: str):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, OSError) as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        text = str(exc).strip().splitlines()[0][:200] if str(exc).strip() else type(exc).__name__
        raise InputError(f"{path}: damaged {what} ({text})") from None


def run_kind(record) -> str:
    """The ``kind`` of a ``run.json`` record (``highlight`` for records written before kinds existed)."""
    kind = record.get("kind", "highlight") if isinstance(record, dict) else "highlight"
    return kind if isinstance(kind, str) else "highlight"


def read_run_start(run_dir: str | os.PathLike, kind: str = "highlight", outputs=OUTPUT_FILES):
    """(config, mesh path) of a run of ``kind``, checking that the mesh file is unchanged.

    The config is a :class:`~hl.config.HighlightConfig` for a highlight and a
    :class:`~hl.stylize.config.StyleConfig` for a stylization, read with the
    same strict checks. A run of another kind is refused with the command
    that continues it.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(f"{run_dir}: no such run directory")
    for name in ("config.json", "run.json"):
        if not (run_dir / name).is_file():
            raise InputError(f"{run_dir}: not a {kind} run directory (no {name})")
    record = _read_json(run_dir / "run.json", "run record")
    found = run_kind(record)
    if found != kind:
        hint = f"; continue it with: hl {found} --resume {run_dir}" if found in KINDS else ""
        raise InputError(f"{run_dir}: a {found} run, not a {kind} run{hint}")
    data = _read_json(run_dir / "config.json", "run configuration")
    if kind == "stylize":
        from .stylize.config import style_config_from_dict

        config = style_config_from_dict(data).validate()
    else:
        config = config_from_dict(data).validate()
    if isinstance(record, dict) and "refined_from" in record:  # resuming would drop its clicks
        raise InputError(f"{run_dir}: a refinement by clicks; continue it with: hl refine {run_dir} "
                         f"(it keeps its clicks)")
    if not isinstance(record, dict) or not isinstance(record.get("mesh"), str):
        raise InputError(f"{run_dir}: this run was not made from a mesh file and cannot be resumed")
    if not isinstance(record.get("mesh_sha256"), str):
        raise InputError(f"{run_dir / 'run.json'}: damaged run record (no mesh checksum)")
    mesh = Path(record["mesh"])
    if not mesh.is_file():
        raise InputError(f"{run_dir}: its input mesh {mesh} is gone")
    if _sha256(mesh) != record["mesh_sha256"]:
        raise InputError(f"{run_dir}: its input mesh {mesh} changed since the run started")
    _check_not_an_output(run_dir, mesh, outputs)
    read_checkpoint_meta(run_dir / CHECKPOINT_FILE)  # a missing or damaged checkpoint stops here, early
    _warn_if_versions_changed(run_dir, record)
    return config, mesh


def write_run(run_dir: str | os.PathLike, result, highlighter, complete: bool = True) -> None:
    """Write every output of ``result`` (a :class:`~hl.highlighter.Highlight`) into ``run_dir``."""
    run_dir = Path(run_dir)
    (run_dir / "renders").mkdir(exist_ok=True)
    hm = result.mesh
    save_probabilities(run_dir / "probabilities.npy", hm.p)
    write_mesh(run_dir / "highlight.ply", hm.V, hm.F, vertex_colors=highlight_colors(hm.p, result.config.threshold),
               vertex_attributes={PLY_PROPERTY: hm.p})
    hm.field.save(run_dir)
    _write_log(run_dir / "log.csv", result.history)
    _write_figures(run_dir, result, highlighter)
    finish_record(run_dir, result.iterations_done, complete)


def finish_record(run_dir: str | os.PathLike, iterations_done: int, complete: bool, **updates) -> None:
    """Set ``run.json``'s status (``complete`` or ``interrupted``) and iterations done, plus ``updates``."""
    path = Path(run_dir) / "run.json"
    record = json.loads(path.read_text())
    record.update(status="complete" if complete else "interrupted", iterations_done=iterations_done, **updates)
    write_text_atomic(path, json.dumps(record, indent=2))


def sha256_of(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file's bytes (what ``run.json`` records of the input mesh)."""
    return _sha256(Path(path))


def write_log(path: str | os.PathLike, history: list) -> None:
    """``log.csv``: one row per iteration (iteration, loss, similarity, seconds)."""
    _write_log(Path(path), history)


def write_config(run_dir: str | os.PathLike, config) -> None:
    """(Re)write ``config.json`` of ``run_dir`` from a HighlightConfig (as :func:`write_run_start` writes it),
    e.g. when a refinement ran more iterations than planned."""
    write_text_atomic(Path(run_dir) / "config.json", json.dumps(dataclasses.asdict(config), indent=2))


def update_run_record(run_dir: str | os.PathLike, **fields) -> None:
    """Add ``fields`` (JSON-ready) to ``run.json`` of ``run_dir`` (e.g. a refinement's ``seconds``)."""
    path = Path(run_dir) / "run.json"
    record = json.loads(path.read_text())
    record.update(fields)
    write_text_atomic(path, json.dumps(record, indent=2))


def _write_log(path: Path, history: list) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=["iteration", "loss", "similarity", "seconds"])
    writer.writeheader()
    writer.writerows(history)
    write_text_atomic(path, buffer.getvalue())


def _blend(p: np.ndarray) -> np.ndarray:
    return GRAY + np.asarray(p, np.float64)[:, None] * (HIGHLIGHT - GRAY)


def final_caption(result, guidance: str) -> str:
    """What ``renders/final.png`` shows: the prompt (or the guidance), the share highlighted, the threshold.

    Parameters
    ----------
    result : Highlight
        A finished or interrupted highlight.
    guidance : str
        Name of its guidance (``"clip"`` shows the prompt).
    """
    threshold = result.config.threshold
    share_v, share_a = highlighted_share(result.mesh.V, result.mesh.F, result.mesh.p >= threshold)
    what = result.config.prompt if guidance == "clip" else f"{guidance} guidance"
    return (f"{what}\n{share_v:.1%} of the vertices highlighted ({share_a:.1%} of the surface), "
            f"p \u2265 {threshold:g}, after {result.iterations_done} iterations")


def _write_figures(run_dir: Path, result, highlighter) -> None:
    V, F = result.mesh.V, result.mesh.F
    azim, elev = result.config.views.primary_view or (0.0, 0.0)
    views = np.array([[azim + k * math.pi / 3, elev + math.radians(15)] for k in range(6)])
    images = render_views(V, F, highlight_colors(result.mesh.p, result.config.threshold), views=views,
                          resolution=320, rasterizer=highlighter.rasterizer)
    grid = tile(images, 3)
    fig = new_figure((grid.shape[1] / 100, grid.shape[0] / 100))  # one image pixel per figure pixel
    ax = fig.add_axes((0, 0, 1, 1))
    ax.imshow(grid)
    ax.axis("off")
    ax.set_title(final_caption(result, highlighter.guidance.name), fontsize=11)
    save_figure(run_dir / "renders" / "final.png", fig)

    snapshots = result.snapshots[-7:] if len(result.snapshots) > 7 else result.snapshots
    fig = new_figure((2.6 * len(snapshots), 2.9))
    axes = fig.subplots(1, len(snapshots), squeeze=False)
    for ax, (iteration, p) in zip(axes[0], snapshots):
        image = render_views(V, F, _blend(p), views=[(azim, elev)], resolution=256,
                             rasterizer=highlighter.rasterizer)[0]
        ax.imshow(image)
        ax.set_title(f"iteration {iteration}", fontsize=10)
        ax.axis("off")
    fig.suptitle(result.config.prompt if highlighter.guidance.name == "clip"
                 else f"{highlighter.guidance.name} guidance", fontsize=10)
    save_figure(run_dir / "renders" / "progress.png", fig)

    write_loss_figure(run_dir / "loss.png", result.history, highlighter.guidance.name, result.config.prompt)


def write_loss_figure(path: str | os.PathLike, history: list, guidance: str, prompt: str) -> None:
    """``loss.png``: CLIP similarity per iteration (higher is better), or another guidance's loss (log scale).

    Parameters
    ----------
    history : list of dict
        ``iteration``, ``loss``, ``similarity`` per iteration.
    guidance : str
        ``"clip"`` plots the similarity and titles the figure with ``prompt``.
    """
    clip = guidance == "clip"
    title = prompt if clip else f"{guidance} guidance (image-space loss)"
    fig = new_figure((6, 3.5))
    ax = fig.subplots()
    if history:
        it = np.array([h["iteration"] for h in history])
        # CLIP: similarity, higher is better; other guidances: their loss, on a log scale
        y = np.array([h["similarity"] if clip else h["loss"] for h in history])
        ax.plot(it, y, lw=0.6, alpha=0.5, label="per iteration")
        window = max(1, len(y) // 50)
        if window > 1:
            smooth = np.convolve(y, np.ones(window) / window, mode="valid")
            ax.plot(it[window - 1:], smooth, lw=1.5, label=f"mean of {window}")
        if not clip and np.all(y > 0):
            ax.set_yscale("log")
        ax.legend(loc="lower right" if clip else "upper right", fontsize=8)
    ax.set_xlabel("iteration")
    ax.set_ylabel("CLIP similarity" if clip else "loss")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    save_figure(path, fig)


def load_run(run_dir: str | os.PathLike) -> HighlightedMesh:
    """The highlighted mesh of a run: geometry (input order), probabilities and field."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(f"{run_dir}: no such run directory")
    if (run_dir / "run.json").is_file():
        kind = run_kind(_read_json(run_dir / "run.json", "run record"))
        if kind != "highlight":
            raise InputError(f"{run_dir}: a {kind} run, not a highlight run (it has no region)")
    for name in ("probabilities.npy", "highlight.ply", "field.json", "field.safetensors"):
        if not (run_dir / name).is_file():
            raise InputError(f"{run_dir}: not a finished highlight run (no {name})")
    mesh = load_mesh(run_dir / "highlight.ply")
    p = load_probabilities(run_dir / "probabilities.npy", mesh.n_vertices)
    return HighlightedMesh(mesh.V, mesh.F, p, HighlightField.load(run_dir))
