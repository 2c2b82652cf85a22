"""Localised stylization: where the style may go, and what the rest keeps.

The region is a probability per vertex of MESH, from a highlight run of the
same mesh (``--within RUN``), a probabilities file (``--within-probabilities``),
an array, or a highlight made on the spot (``--object O --region R``). Each
vertex then takes ``w * style + (1 - w) * MESH's own look`` in colour and
``w * d`` in displacement, with ``w = p`` (soft) or ``w = [p >= threshold]``
(mask); CLIP sees the whole blended object. MESH's own look is its vertex
colours when its file has them (read with trimesh), else hl's gray.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..highlighted_mesh import GRAY
from ..mesh import Mesh
from ..probabilities import load_probabilities, validate_probabilities

log = logging.getLogger("hl")


def run_probabilities(run_dir, mesh: Mesh) -> np.ndarray:
    """p (n,) float32 of the highlight run ``run_dir``, which must be a run of ``mesh``.

    The run's ``run.json`` records its mesh's vertex count and SHA-256; a
    different count, or different bytes whose geometry also differs from the
    run's ``highlight.ply``, is another mesh and refused.

    Raises
    ------
    InputError
        No finished highlight run there, or a run of another mesh.
    """
    from ..run_dir import _read_json, run_kind, sha256_of

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(f"{run_dir}: no such run directory")
    if not (run_dir / "run.json").is_file() or not (run_dir / "probabilities.npy").is_file():
        raise InputError(f"{run_dir}: not a finished highlight run (needs run.json and probabilities.npy)")
    record = _read_json(run_dir / "run.json", "run record")
    if not isinstance(record, dict) or run_kind(record) != "highlight":
        raise InputError(f"{run_dir}: not a highlight run (a {run_kind(record)} run has no region)")
    n = record.get("n_vertices")
    if n != mesh.n_vertices:
        raise InputError(f"{run_dir}: a run of another mesh ({n} vertices; this mesh has {mesh.n_vertices})")
    same = (mesh.source is not None and isinstance(record.get("mesh_sha256"), str)
            and Path(mesh.source).is_file() and sha256_of(mesh.source) == record["mesh_sha256"])
    if not same:  # another file: the same mesh only if the run's own copy of the geometry is this one
        from ..mesh import load_mesh

        ply = run_dir / "highlight.ply"
        other = load_mesh(ply) if ply.is_file() else None
        if other is None or not (np.array_equal(other.V, mesh.V) and np.array_equal(other.F, mesh.F)):
            raise InputError(f"{run_dir}: a run of another mesh (its input's sha256 and geometry differ from "
                             f"{mesh.source or 'this mesh'})")
    return load_probabilities(run_dir / "probabilities.npy", mesh.n_vertices)


def resolve_within(within, mesh: Mesh) -> tuple[np.ndarray | None, str]:
    """The region's p (n,) float32 for ``mesh`` and a description of where it came from.

    Parameters
    ----------
    within : None, run directory, .npy path, (n,) array, HighlightedMesh or Highlight
        None: the whole mesh (returns ``(None, "")``).
    mesh : Mesh

    Raises
    ------
    InputError
        A foreign run, a file or array of the wrong length, values outside [0, 1].
    """
    if within is None:
        return None, ""
    if isinstance(within, (str, Path)):
        path = Path(within)
        if path.is_dir():
            return run_probabilities(path, mesh), f"run {path}"
        return load_probabilities(path, mesh.n_vertices), f"probabilities {path}"
    p = getattr(within, "probabilities", None)  # a Highlight
    if p is None:
        p = getattr(within, "p", None)  # a HighlightedMesh
    if p is None:
        p = within
    return validate_probabilities(np.asarray(p), mesh.n_vertices, source="within"), "probabilities"


def input_colors(mesh: Mesh) -> tuple[np.ndarray, str]:
    """MESH's own look as per-vertex colours (n, 3) float32 in [0, 1], and what it is.

    The vertex colours of the file it was read from (PLY, OBJ ``v x y z r g b``,
    GLB COLOR_0, through trimesh), else hl's gray (180, 180, 180).
    """
    gray = np.tile(GRAY.astype(np.float32), (mesh.n_vertices, 1))
    if mesh.source is None:
        return gray, "gray"
    import trimesh

    try:
        loaded = trimesh.load(mesh.source, process=False, force="mesh")
        visual = loaded.visual
        if visual.kind == "vertex" and len(loaded.vertices) == mesh.n_vertices:
            colors = np.asarray(visual.vertex_colors)[:, :3].astype(np.float32) / 255
            return colors, "its vertex colours"
    except Exception as exc:  # a file hl.mesh read but whose colours trimesh cannot: say so, take gray
        log.warning("%s: its colours could not be read (%s); the rest stays gray", mesh.source, type(exc).__name__)
    return gray, "gray"


def region_weights(p: np.ndarray | None, mode: str, threshold: float) -> np.ndarray | None:
    """Blend weights w (n,) float32 from p: p itself (``soft``), ``p >= threshold`` (``mask``), None (``whole``)."""
    if p is None or mode == "whole":
        return None
    if mode == "soft":
        return np.asarray(p, np.float32)
    return (np.asarray(p) >= threshold).astype(np.float32)


def describe(mode: str, threshold: float, source: str) -> dict:
    """What ``styled.ply`` records about the mode that made it (JSON-ready)."""
    record = {"mode": mode}
    if mode == "mask":
        record["threshold"] = threshold
    if mode != "whole":
        record["within"] = source
    return record


def record_comment(prompt: str, guidance: str, mode_record: dict) -> str:
    """The PLY header comment of ``styled.ply``: ``hl-stylize {json}`` on one ASCII line."""
    return "hl-stylize " + json.dumps({"prompt": prompt, "guidance": guidance, **mode_record}, ensure_ascii=True)
