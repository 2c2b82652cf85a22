"""segmentation: several text prompts -> one label per face, by graph cut.

The paper's multi-class segmentation: localise each class on its own with
the highlighter, then let a multi-label graph cut (alpha-expansion on the
face graph) turn all classes' probabilities into one smooth labelling whose
boundaries prefer the mesh's concave creases::

    import segmentation as seg
    result = seg.segment(V, F, P, names=["head", "torso", "legs"], smoothness=0.05)
    result.labels                     # (m,) int64, one class per face
    result.save("out/")               # labels.npy, labels.json, segmentation.ply, parts/*.ply, renders/

    # or straight from text, one highlighter run per class:
    P, runs = seg.highlight_classes(mesh, object="person", regions=["head", "torso", "legs"])

Pure functions on arrays underneath: :func:`face_graph`, :func:`alpha_expansion`,
:func:`multilevel_expansion` (its coarse-to-fine form, the default on large meshes),
:func:`merge_small_parts`, :func:`export_segmentation`.
"""

from .alpha_expansion import ExpansionResult, alpha_expansion, expansion_move, potts_energy
from .cleanup import connected_parts, merge_small_parts
from .graph import FaceGraph, face_graph, shared_edges
from .multilevel import multilevel_expansion
from .segment import SMOOTHNESS, Segmentation, segment, vertex_labels
from .unary import data_costs, face_probabilities, normalize_rows, with_none_class

__all__ = [
    "ExpansionResult", "FaceGraph", "SMOOTHNESS", "Segmentation", "alpha_expansion", "connected_parts",
    "data_costs", "expansion_move", "export_segmentation", "face_graph", "face_probabilities",
    "highlight_classes", "merge_small_parts", "multilevel_expansion", "normalize_rows", "potts_energy", "segment",
    "shared_edges", "vertex_labels", "with_none_class",
]


def __getattr__(name):
    # export and the highlighter runs pull in heavier modules (trimesh, torch): load on use.
    if name == "export_segmentation":
        from .export import export_segmentation
        return export_segmentation
    if name == "highlight_classes":
        from .regions import highlight_classes
        return highlight_classes
    raise AttributeError(f"module 'segmentation' has no attribute {name!r}")
