"""Round trips through pymeshlab (imported lazily: it is a large extra)."""

from __future__ import annotations

import numpy as np

from hl.errors import InputError


def run_filter(V: np.ndarray, F: np.ndarray, filter_name: str, **params) -> tuple[np.ndarray, np.ndarray]:
    """Apply one pymeshlab filter to (V, F) and return the compacted result.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    filter_name : str
        A ``pymeshlab.MeshSet`` method, e.g. ``"meshing_isotropic_explicit_remeshing"``.
    **params
        Its arguments.

    Returns
    -------
    V : (n', 3) float64
    F : (m', 3) int64
        Unreferenced vertices removed.
    """
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=np.ascontiguousarray(V, np.float64),
                               face_matrix=np.ascontiguousarray(F, np.int32)))
    try:
        getattr(ms, filter_name)(**params)
        ms.meshing_remove_unreferenced_vertices()
    except pymeshlab.PyMeshLabException as exc:
        raise InputError(f"pymeshlab {filter_name} failed: {exc}") from None
    mesh = ms.current_mesh()
    V_out = np.asarray(mesh.vertex_matrix(), dtype=np.float64)
    F_out = np.asarray(mesh.face_matrix(), dtype=np.int64)
    if len(F_out) == 0:
        raise InputError(f"pymeshlab {filter_name} left no faces")
    return V_out, F_out
