"""Export of the mask on screen, with the viewer's threshold applied.

Three files, each readable by the other commands and by the usual tools:

* ``NAME.mask-tT.npy``: float32 per vertex, 1 where ``p >= T`` and 0 elsewhere (input vertex order;
  ``hl-edit --probabilities``, ``hl render --probabilities``);
* ``NAME.mask-tT.ply``: the whole mesh, highlighted vertices yellow, the mask as the float vertex
  property ``highlight`` (plus the ``.probabilities.npy`` sidecar, so ``hl-edit --from`` takes it);
* ``NAME.selected-tT.ply``: the selected submesh, the faces whose three vertices are in the mask
  with only the vertices they use (MeshLab, Blender, trimesh).

Files are written atomically and never over an existing file: a name that is taken gets ``-2``,
``-3``, ... before its suffix.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import InputError

KINDS = ("mask", "mesh", "submesh")


def mask_of(p: np.ndarray, threshold: float) -> np.ndarray:
    """(n,) bool, ``p >= threshold``."""
    return np.asarray(p) >= threshold


def selected_submesh(V: np.ndarray, F: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Faces whose three vertices are in ``mask``, with only the vertices they use.

    Returns
    -------
    V_part : (n', 3) float64
    F_part : (m', 3) int64
    vertex_index : (n',) int64
        Index of each kept vertex in ``V``.
    """
    faces = F[np.asarray(mask)[F].all(axis=1)]
    used, inverse = np.unique(faces, return_inverse=True)
    return V[used], inverse.reshape(-1, 3).astype(np.int64), used.astype(np.int64)


def free_name(folder: Path, stem: str, suffix: str) -> Path:
    """``folder/stem+suffix``, or with ``-2``, ``-3``, ... when that (or one of its sidecars) exists."""
    from ..highlighted_mesh import sidecar_paths

    k = 1
    while True:
        candidate = folder / f"{stem}{'' if k == 1 else f'-{k}'}{suffix}"
        if not any(p.exists() for p in (candidate, *sidecar_paths(candidate))):
            return candidate
        k += 1


def export_mask(kind: str, V: np.ndarray, F: np.ndarray, p: np.ndarray, threshold: float,
                folder: str | os.PathLike, name: str) -> Path:
    """Write the ``kind`` export (module docstring) of ``p >= threshold`` into ``folder``; return its path.

    Parameters
    ----------
    kind : ``"mask"``, ``"mesh"`` or ``"submesh"``
    V : (n, 3) float64, F : (m, 3) int64, p : (n,) float32
    threshold : float in [0, 1]
    folder : existing writable folder
    name : file name stem, e.g. the run's name

    Raises
    ------
    InputError
        The folder is missing or not writable, or the submesh would be empty.
    """
    from ..atomic import check_writable_dir
    from ..highlighted_mesh import HighlightedMesh, highlight_colors, save_highlighted, write_mesh
    from ..probabilities import save_probabilities

    if kind not in KINDS:
        raise ValueError(f"unknown export {kind!r}")
    folder = check_writable_dir(folder)
    mask = mask_of(p, threshold)
    tag = f"t{threshold:.2f}"
    if kind == "mask":
        path = free_name(folder, f"{name}.mask-{tag}", ".npy")
        save_probabilities(path, mask.astype(np.float32))
    elif kind == "mesh":
        path = free_name(folder, f"{name}.mask-{tag}", ".ply")
        save_highlighted(HighlightedMesh(V, F, mask.astype(np.float32)), path)
    else:
        Vp, Fp, _ = selected_submesh(V, F, mask)
        if len(Fp) == 0:
            raise InputError(f"no face has all three vertices at p >= {threshold:.2f}; nothing to export")
        path = free_name(folder, f"{name}.selected-{tag}", ".ply")
        write_mesh(path, Vp, Fp, vertex_colors=highlight_colors(np.ones(len(Vp))))
    return path
