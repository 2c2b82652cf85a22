"""Writing a segmentation to disk.

::

    OUT_DIR/
      labels.npy               int64 (m,), class id per face, input face order
      vertex_labels.npy        int64 (n,), class id per vertex (area-weighted vote of its faces)
      labels.json              id -> name, per-class area share and face count, colours,
                               part files, graph-cut energies and settings
      segmentation.ply         input geometry with one face colour per class
      parts/<name>.ply         one submesh per non-empty class (its faces, only the vertices they use)
      renders/segmentation.png four views with a legend

Every file is written atomically (``hl.atomic``); the input mesh is never
touched. Part files of an earlier export into the same folder that this one
no longer writes are removed, so ``parts/`` always holds every face once.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np

from hl.errors import InputError

from .unary import NONE_NAME

#: Distinct class colours (matplotlib's tab10, then its lighter tab20 partners), RGB 0-255.
PALETTE = np.array([
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (188, 189, 34), (23, 190, 207), (127, 127, 127),
    (174, 199, 232), (255, 187, 120), (152, 223, 138), (255, 152, 150), (197, 176, 213),
    (196, 156, 148), (247, 182, 210), (219, 219, 141), (158, 218, 229), (199, 199, 199),
], dtype=np.uint8)
NONE_COLOR = np.array((225, 225, 225), dtype=np.uint8)
FORMAT = "hl.segmentation"
VERSION = 1


def class_colors(names) -> np.ndarray:
    """(K, 4) uint8 RGBA, one distinct colour per class ("none" light gray)."""
    colors = []
    k = 0
    for name in names:
        if name == NONE_NAME:
            rgb = NONE_COLOR
        elif k < len(PALETTE):
            rgb = PALETTE[k]
            k += 1
        else:  # beyond 20 classes: golden-ratio hues
            import colorsys

            h = (k * 0.618033988749895) % 1.0
            rgb = np.round(np.array(colorsys.hsv_to_rgb(h, 0.65, 0.9)) * 255).astype(np.uint8)
            k += 1
        colors.append(np.r_[rgb, 255])
    return np.asarray(colors, dtype=np.uint8)


def part_filenames(names) -> list:
    """A safe, unique file name (no folder) per class name: ``head.ply``, ``left_arm.ply``..."""
    out, used = [], set()
    for k, name in enumerate(names):
        stem = re.sub(r"[^A-Za-z0-9._-]+", "_", str(name)).strip("._") or f"class{k}"
        candidate = stem
        if candidate.lower() in used:
            candidate = f"{stem}_{k}"
        used.add(candidate.lower())
        out.append(candidate + ".ply")
    return out


def submesh(V: np.ndarray, F: np.ndarray, face_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The faces in ``face_mask`` with only the vertices they use.

    Returns
    -------
    V_part : (n', 3) float64
    F_part : (m', 3) int64
        Same face order as in ``F``.
    vertex_index : (n',) int64
        Index of each part vertex in ``V``.
    """
    faces = F[face_mask]
    used, inverse = np.unique(faces, return_inverse=True)
    return V[used], inverse.reshape(-1, 3).astype(np.int64), used.astype(np.int64)


def _prepare_out_dir(out_dir: Path) -> Path:
    from hl.atomic import check_output_dir, make_dirs

    check_output_dir(out_dir)
    make_dirs(out_dir)
    try:
        (out_dir / "parts").mkdir(exist_ok=True)
        (out_dir / "renders").mkdir(exist_ok=True)
    except OSError as exc:
        raise InputError(f"{out_dir}: cannot create the output folders ({exc.strerror or exc})") from None
    return out_dir


def export_segmentation(seg, out_dir: str | os.PathLike, render: bool = True, up: str = "y",
                        sources: dict | None = None, mesh_path: str | os.PathLike | None = None) -> dict:
    """Write a :class:`~segmentation.segment.Segmentation` into ``out_dir`` (module docstring).

    Parameters
    ----------
    seg : Segmentation
    out_dir : path
        Created if missing, with its missing parents.
    render : bool
        Also write ``renders/segmentation.png``.
    up : str
        Up axis for the render.
    sources : dict of name -> str, optional
        Where each class's probabilities came from (recorded in labels.json).
    mesh_path : path, optional
        The input mesh (recorded in labels.json).

    Returns
    -------
    dict of str -> Path
        What was written (``labels``, ``vertex_labels``, ``json``, ``mesh``,
        ``parts`` (list), ``render``).
    """
    from hl.atomic import atomic_path, write_text_atomic
    from hl.highlighted_mesh import write_mesh

    out_dir = _prepare_out_dir(Path(out_dir))
    V, F, labels, names = seg.V, seg.F, np.asarray(seg.labels, dtype=np.int64), list(seg.names)
    if labels.shape != (len(F),):
        raise ValueError(f"labels have shape {labels.shape}, the mesh has {len(F)} faces")
    K = len(names)
    colors = class_colors(names)
    share = seg.area_share()
    counts = np.bincount(labels, minlength=K)
    written: dict = {}

    with atomic_path(out_dir / "labels.npy") as tmp:
        np.save(tmp, labels)
    written["labels"] = out_dir / "labels.npy"
    vlabels = seg.vertex_labels()
    with atomic_path(out_dir / "vertex_labels.npy") as tmp:
        np.save(tmp, vlabels)
    written["vertex_labels"] = out_dir / "vertex_labels.npy"

    write_mesh(out_dir / "segmentation.ply", V, F, face_colors=colors[labels])
    written["mesh"] = out_dir / "segmentation.ply"

    previous = _previous_parts(out_dir)
    files = part_filenames(names)
    parts = {}
    for k, (name, filename) in enumerate(zip(names, files)):
        if counts[k] == 0:
            continue
        Vp, Fp, _ = submesh(V, F, labels == k)
        write_mesh(out_dir / "parts" / filename, Vp, Fp, face_colors=np.tile(colors[k], (len(Fp), 1)))
        parts[name] = f"parts/{filename}"
    for stale in previous - set(parts.values()):
        path = out_dir / stale
        if path.is_file() and path.parent == out_dir / "parts":
            path.unlink()
    written["parts"] = [out_dir / p for p in parts.values()]

    record = {
        "format": FORMAT, "version": VERSION,
        "mesh": str(Path(mesh_path).resolve()) if mesh_path else None,
        "n_vertices": int(len(V)), "n_faces": int(len(F)),
        "labels": {str(k): name for k, name in enumerate(names)},
        "area_share": {name: round(float(share[k]), 6) for k, name in enumerate(names)},
        "n_faces_per_class": {name: int(counts[k]) for k, name in enumerate(names)},
        "colors": {name: "#%02x%02x%02x" % tuple(int(c) for c in colors[k, :3]) for k, name in enumerate(names)},
        "parts": parts,
        "graph_cut": {
            "smoothness": seg.smoothness, "energy_before": seg.energy_before,
            "energy_after": seg.energy_after, "energy_final": seg.energy_final,
            "cycles": seg.cycles, "moves": seg.moves, "seconds": round(seg.seconds, 4),
            "min_part": seg.min_part, "none_label": NONE_NAME in names, "solver": seg.solver,
            "face_probability": "mean of the face's vertex probabilities",
        },
    }
    if sources:
        record["sources"] = {str(k): str(v) for k, v in sources.items()}
    write_text_atomic(out_dir / "labels.json", json.dumps(record, indent=2))
    written["json"] = out_dir / "labels.json"

    if render:
        written["render"] = render_segmentation(out_dir / "renders" / "segmentation.png", V, F, labels, names,
                                                colors, share, up=up)
    return written


def _previous_parts(out_dir: Path) -> set:
    try:
        record = json.loads((out_dir / "labels.json").read_text())
        return {str(p) for p in record.get("parts", {}).values() if str(p).startswith("parts/")}
    except (OSError, ValueError, AttributeError):
        return set()


def render_segmentation(path: str | os.PathLike, V: np.ndarray, F: np.ndarray, labels: np.ndarray, names,
                        colors: np.ndarray | None = None, share: np.ndarray | None = None, up: str = "y",
                        resolution: int = 320, title: str | None = None) -> Path:
    """Four views of the labelled mesh with a legend (class name and area share), as PNG.

    Parameters
    ----------
    path : path of the PNG
    V : (n, 3) float64, F : (m, 3) int64, labels : (m,) int64
    names : K class names
    colors : (K, 3|4) uint8, optional
    share : (K,) float, optional
        Area share per class, shown in the legend.
    """
    from matplotlib.patches import Patch

    from hl.render import new_figure, render_grid, save_figure

    colors = class_colors(names) if colors is None else np.asarray(colors)
    image = render_grid(V, F, face_colors=colors[labels], n_views=4, resolution=resolution, up=up)
    h, w = image.shape[:2]
    fig = new_figure((w / 100, h / 100 + 0.6))
    ax = fig.add_axes([0, 0.6 / (h / 100 + 0.6), 1, h / 100 / (h / 100 + 0.6)])
    ax.imshow(image)
    ax.axis("off")
    handles = []
    for k, name in enumerate(names):
        label = name if share is None else f"{name} ({100 * share[k]:.0f}%)"
        handles.append(Patch(facecolor=np.asarray(colors[k, :3]) / 255, edgecolor="k", linewidth=0.5, label=label))
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 6), frameon=False, fontsize=10)
    if title:
        fig.suptitle(title, fontsize=10)
    return save_figure(path, fig)
