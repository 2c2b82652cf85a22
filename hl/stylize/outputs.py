"""A stylize run directory: what it holds, writing it, reading it back for ``--resume``.

An ordinary hl run directory (:mod:`hl.run_dir` writes the shared record:
``config.json``, ``run.json`` with ``"kind": "stylize"``, the checkpoint,
``log.csv``, ``loss.png``), whose results are::

    RUN_DIR/
      styled.ply                  MESH's vertices (file order) moved by the displacement, MESH's faces,
                                  vertex colours, double coordinates; its header comment
                                  "hl-stylize {json}" records the prompt, guidance and mode
      colors.npy                  (n, 3) float32 in [0, 1]
      displacement.npy            (n,) float32, mesh units, along the input's vertex normals
      style_field.safetensors     the style field's weights ...
      style_field.json            ... architecture, normaliser and prompt (StyleField.load)
      within_probabilities.npy    the region's p (localised runs only)
      styled.glb, styled.obj      on request (--format)
      renders/final.png           six views of the result, captioned
      renders/progress.png        the style at several iterations
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from ..errors import InputError
from .. import run_dir as runs

RESULT_FILES = ("styled.ply", "colors.npy", "displacement.npy", "style_field.safetensors", "style_field.json")
WITHIN_FILE = "within_probabilities.npy"
#: Extra mesh formats a run can also write.
FORMATS = ("glb", "obj")
#: Every file a stylize run writes; ``--overwrite`` removes exactly these.
OUTPUT_FILES = RESULT_FILES + ("config.json", "run.json", "checkpoint.safetensors", "log.csv", "loss.png",
                               "renders/final.png", "renders/progress.png", WITHIN_FILE, "styled.glb", "styled.obj")


def check_formats(formats) -> tuple[str, ...]:
    """The extra formats asked for, lower case, checked against :data:`FORMATS`."""
    out = []
    for f in formats or ():
        f = str(f).lower().lstrip(".")
        if f == "ply":
            continue  # always written
        if f not in FORMATS:
            raise InputError(f"--format {f}: styled.ply is always written; extra formats are {', '.join(FORMATS)}")
        if f not in out:
            out.append(f)
    return tuple(out)


def prepare(run_dir, overwrite: bool = False, create: bool = True) -> Path:
    """:func:`hl.run_dir.prepare_run_dir` for a stylize run."""
    return runs.prepare_run_dir(run_dir, overwrite=overwrite, create=create)


def write_start(run_dir, stylizer, p: np.ndarray | None, formats=(), record: dict | None = None) -> None:
    """Record config, mesh and region before optimising (what ``--resume`` needs)."""
    from ..probabilities import save_probabilities

    extra = {"guidance": getattr(stylizer.guidance, "name", "custom"), "formats": list(formats), **(record or {})}
    runs.write_run_start(run_dir, stylizer, extra=extra, kind="stylize", outputs=OUTPUT_FILES)
    if p is not None:
        save_probabilities(Path(run_dir) / WITHIN_FILE, p)


def read_start(run_dir):
    """(config, mesh path, region p or None, run record) of a stylize run, checked for ``--resume``."""
    from ..probabilities import load_probabilities

    run_dir = Path(run_dir)
    config, mesh_path = runs.read_run_start(run_dir, kind="stylize", outputs=OUTPUT_FILES)
    record = runs._read_json(run_dir / "run.json", "run record")
    p = None
    if config.within.mode != "whole":
        if not (run_dir / WITHIN_FILE).is_file():
            raise InputError(f"{run_dir}: a localised run without its region ({WITHIN_FILE} is missing)")
        p = load_probabilities(run_dir / WITHIN_FILE, record.get("n_vertices"))
    return config, mesh_path, p, record


def write_outputs(run_dir, result, stylizer, complete: bool = True) -> None:
    """Write every result of ``result`` (a :class:`~hl.stylize.stylizer.Stylization`) into ``run_dir``."""
    from ..atomic import atomic_path
    from ..highlighted_mesh import write_mesh
    from .within import describe, record_comment

    run_dir = Path(run_dir)
    (run_dir / "renders").mkdir(exist_ok=True)
    config = result.config
    guidance = getattr(stylizer.guidance, "name", "custom")
    mode = describe(config.within.mode, config.within.threshold, config.within.source)
    V, F, colors = result.V, result.F, result.color_bytes
    write_mesh(run_dir / "styled.ply", V, F, vertex_colors=colors,
               comments=[record_comment(config.prompt, guidance, mode)])
    for name, array in (("colors.npy", result.colors), ("displacement.npy", result.displacement)):
        with atomic_path(run_dir / name) as tmp:
            with open(tmp, "wb") as f:
                np.save(f, array, allow_pickle=False)
    result.field.save(run_dir)
    record = runs._read_json(run_dir / "run.json", "run record")
    for fmt in record.get("formats", []):
        write_mesh(run_dir / f"styled.{fmt}", V, F, vertex_colors=colors)
    runs.write_log(run_dir / "log.csv", result.history)
    write_figures(run_dir, result, stylizer)
    runs.finish_record(run_dir, result.iterations_done, complete, within=mode)


def caption(result, guidance: str) -> str:
    """What ``renders/final.png`` says: the prompt (or the guidance), the mode, the displacement, iterations."""
    config = result.config
    what = config.prompt if guidance == "clip" else f"{guidance} guidance (no CLIP)"
    diag = float(np.linalg.norm(np.ptp(result.mesh.V, axis=0)))
    d = np.abs(result.displacement)
    moved = f"displacement up to {d.max() / diag:.1%} of the diagonal" if len(d) and diag > 0 else "no displacement"
    mode = config.within.mode
    where = {"whole": "whole mesh", "soft": f"inside the region (blended by p, {config.within.source})",
             "mask": f"inside the region (p \u2265 {config.within.threshold:g}, {config.within.source})"}[mode]
    return f"{what}\n{where}; {moved}; after {result.iterations_done} iterations"


def write_figures(run_dir: Path, result, stylizer) -> None:
    """``renders/final.png``, ``renders/progress.png`` and ``loss.png``."""
    from ..render import new_figure, render_views, save_figure, tile

    guidance = getattr(stylizer.guidance, "name", "custom")
    azim, elev = result.config.views.primary_view or (0.0, 0.0)
    views = np.array([[azim + k * math.pi / 3, elev + math.radians(15)] for k in range(6)])
    up = result.config.up
    images = render_views(result.V, result.F, result.color_bytes, views=views, resolution=320, up=up)
    grid = tile(images, 3)
    fig = new_figure((grid.shape[1] / 100, grid.shape[0] / 100))
    ax = fig.add_axes((0, 0, 1, 1))
    ax.imshow(grid)
    ax.axis("off")
    ax.set_title(caption(result, guidance), fontsize=11)
    save_figure(run_dir / "renders" / "final.png", fig)

    snapshots = result.snapshots[-7:] if len(result.snapshots) > 7 else result.snapshots
    fig = new_figure((2.6 * len(snapshots), 2.9))
    axes = fig.subplots(1, len(snapshots), squeeze=False)
    for ax, (iteration, values) in zip(axes[0], snapshots):
        V = result.mesh.V + (values[:, 3].astype(np.float64) / stylizer.normalizer.scale)[:, None] * result.normals
        image = render_views(V, result.F, np.clip(values[:, :3], 0, 1), views=[(azim, elev)], resolution=256,
                             up=up)[0]
        ax.imshow(image)
        ax.set_title(f"iteration {iteration}", fontsize=10)
        ax.axis("off")
    fig.suptitle(result.config.prompt if guidance == "clip" else f"{guidance} guidance", fontsize=10)
    save_figure(run_dir / "renders" / "progress.png", fig)
    runs.write_loss_figure(run_dir / "loss.png", result.history, guidance, result.config.prompt)


def load_stylize_run(run_dir: str | os.PathLike) -> dict:
    """The results of a finished stylize run: ``V`` (styled), ``F``, ``colors``, ``displacement``, ``record``.

    Raises
    ------
    InputError
        Not a finished stylize run.
    """
    from ..mesh import load_mesh

    run_dir = Path(run_dir)
    for name in ("run.json", "styled.ply", "colors.npy", "displacement.npy"):
        if not (run_dir / name).is_file():
            raise InputError(f"{run_dir}: not a finished stylize run (no {name})")
    record = runs._read_json(run_dir / "run.json", "run record")
    if runs.run_kind(record) != "stylize":
        raise InputError(f"{run_dir}: not a stylize run")
    mesh = load_mesh(run_dir / "styled.ply")
    colors = _read_array(run_dir / "colors.npy", (mesh.n_vertices, 3))
    displacement = _read_array(run_dir / "displacement.npy", (mesh.n_vertices,))
    return {"V": mesh.V, "F": mesh.F, "colors": colors, "displacement": displacement, "record": record}


def _read_array(path: Path, shape) -> np.ndarray:
    try:
        array = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        raise InputError(f"{path}: not a readable .npy array ({str(exc).splitlines()[0][:200]})") from None
    if array.shape != tuple(shape) or array.dtype.kind != "f" or not np.all(np.isfinite(array)):
        raise InputError(f"{path}: expected finite floats of shape {tuple(shape)}, got {array.dtype} {array.shape}")
    return array.astype(np.float32)


def mode_of_ply(path: str | os.PathLike) -> dict | None:
    """The ``hl-stylize`` record in a ``styled.ply`` header (prompt, guidance, mode, ...), or None."""
    with open(path, "rb") as f:
        for raw in f:
            line = raw.decode("ascii", "replace").strip()
            if line == "end_header":
                return None
            if line.startswith("comment hl-stylize "):
                return json.loads(line[len("comment hl-stylize "):])
    return None
