"""Compose: several stylizations of one object, one region each, in one mesh.

The paper's "controlled stylization": K stylized versions of the input (in
any of the forms of :mod:`edits.layers`) and K regions give one mesh with
clear boundaries between the styles, which one holistic prompt cannot do.

* **Probabilities** (K per-vertex maps, e.g. K highlight runs): each vertex
  takes the style whose p is highest, when that p reaches the threshold
  (hard, default), or a blend weighted by p (``soft``: weights ``p_k /
  max(1, sum p)``, the base gets what is left). Vertices no region claims
  keep the base (default: the input's own look).
* **Labels** (one per face, e.g. ``hl-segment``'s ``labels.npy``): every face
  takes the style of its label, so the boundary follows the cut. Colours are
  kept per face corner, so they change crisply from one face to the next
  (files with one colour per vertex get a copy of each boundary vertex per
  label; in a texture every texel takes its face's style); positions stay
  shared, a boundary vertex going to the mean of its labels' positions, so
  the surface does not crack. Faces labelled ``none`` (or -1) keep the base.

In a shared UV atlas the choice (or blend) is made texel by texel, as in
``style``. ``compose`` with one style and one region equals ``style``.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

from hl.errors import InputError

from .layers import MAX_DISTANCE, add_max_distance_option, blend, layer_of
from .plugin import EditPlugin
from .region import check_threshold
from .style import as_styled, base_layer_of, styled_result

if TYPE_CHECKING:
    from hl.highlighted_mesh import HighlightedMesh

    from .styled import StyledHighlightedMesh, StyledMesh

log = logging.getLogger("edits")

#: The class name hl-segment gives to "no part" (segmentation/unary.py); its faces keep the base.
NONE_NAME = "none"


def compose(mesh, styles: Sequence, regions_or_labels, *, base=None, soft: bool = False,
            threshold: float = 0.5, max_distance: float = MAX_DISTANCE) -> "StyledHighlightedMesh":
    """Put ``styles[k]`` where region ``k`` is.

    Parameters
    ----------
    mesh : HighlightedMesh, StyledMesh or hl.mesh.Mesh
        The input; its own look (a StyledMesh's or StyledHighlightedMesh's)
        is the default base.
    styles : sequence of K StyledMesh or paths
    regions_or_labels : sequence of K (n,) float arrays, (n, K) float array, or (m,) int64 labels
        Per-vertex probabilities of each region, or a label per face
        (``k`` takes ``styles[k]``; -1 keeps the base).
    base : StyledMesh or path, optional
        What unclaimed vertices keep (default: the input's own look, gray without).
    soft : bool
        With probabilities: blend by p instead of taking the highest.
    threshold : float in [0, 1]
        With probabilities, hard mode: a vertex is claimed when its highest p reaches this.
    max_distance : float
        As in :func:`edits.style.style`.

    Returns
    -------
    StyledHighlightedMesh
        Same vertices (order kept) and faces; p = the highest p of any region
        (labels: 1 on vertices of styled faces, 0 elsewhere); no field.

    Examples
    --------
    >>> out = compose(hm, ["iron.ply", "jobs.ply", "yeti.ply"], [p_body, p_head, p_legs])   # doctest: +SKIP
    >>> labels, names = load_labels("seg/", len(hm.V), len(hm.F))   # names: head, body, legs  # doctest: +SKIP
    >>> out = compose(hm, ["jobs.ply", "iron.ply", "yeti.ply"], labels)                      # doctest: +SKIP
    """
    hm = _as_highlighted(mesh)
    threshold = check_threshold(threshold)
    styles = [as_styled(s) for s in styles]
    labels = _as_labels(regions_or_labels, len(hm.F))
    P = None if labels is not None else _as_probabilities(regions_or_labels, len(hm.V))
    K = len(styles)
    if K == 0:
        raise InputError("compose needs at least one style")
    if P is not None and P.shape[1] != K:
        raise InputError(f"{_count(K, 'style')} but {_count(P.shape[1], 'region')}: "
                         "give one style per region, in the same order")
    if labels is not None and len(labels) and labels.max() >= K:
        raise InputError(f"{_count(K, 'style')} but the labels have {_count(labels.max() + 1, 'class')}: "
                         "give one style per class, in the order of their ids")
    layers = [base_layer_of(hm, base, max_distance)]
    layers += [layer_of(hm.V, hm.F, s, max_distance, what=f"style {k + 1}") for k, s in enumerate(styles)]
    if labels is not None:
        W, corner, texel, p_out = _label_weights(hm.F, labels, len(hm.V), K)
        V_out, look = blend(hm.V, hm.F, layers, W, texel, corner_weights=corner)
    else:
        weights = _soft_weights if soft else (lambda Q: _hard_weights(Q, threshold))
        W = weights(P)

        def texel(fid, bary):
            return weights(np.einsum("kj,kjc->kc", bary, P[hm.F[fid]]))

        V_out, look = blend(hm.V, hm.F, layers, W, texel)
        p_out = P.max(axis=1)
    counts = ", ".join(f"{s.name} {int(np.sum(W[:, k + 1] == 1))}" for k, s in enumerate(styles))
    log.info("compose: vertices per style: %s; %d keep the base", counts, int(np.sum(W[:, 0] == 1)))
    return styled_result(hm, V_out, p_out.astype(np.float32), look, "compose", field=None)


def _count(n: int, word: str) -> str:
    """``"1 style"``, ``"3 styles"``, ``"2 classes"``."""
    return f"{n} {word}" if n == 1 else f"{n} {word}{'es' if word.endswith('s') else 's'}"


def _as_highlighted(mesh) -> "HighlightedMesh":
    from hl.highlighted_mesh import HighlightedMesh

    from .styled import StyledHighlightedMesh, StyledMesh

    if isinstance(mesh, HighlightedMesh):
        return mesh
    look = mesh.look if isinstance(mesh, StyledMesh) else None
    return StyledHighlightedMesh(mesh.V, mesh.F, np.zeros(len(mesh.V), np.float32), None, look)


def _as_labels(value, n_faces: int) -> np.ndarray | None:
    """(m,) int64 labels when ``value`` is one integer per face, else None (probabilities)."""
    if isinstance(value, np.ndarray) and value.ndim == 1 and np.issubdtype(value.dtype, np.integer):
        if len(value) != n_faces:
            raise InputError(f"labels: {len(value)} labels but the mesh has {n_faces} faces (labels of another mesh?)")
        if len(value) and value.min() < -1:
            raise InputError(f"labels: ids must be >= -1 (-1 keeps the base), found {value.min()}")
        return value.astype(np.int64)
    return None


def _as_probabilities(value, n_vertices: int) -> np.ndarray:
    """(n, K) float64 from K per-vertex arrays or an (n, K) array."""
    from hl.probabilities import validate_probabilities

    if isinstance(value, np.ndarray) and value.ndim == 2:
        columns = [value[:, k] for k in range(value.shape[1])]
    elif isinstance(value, np.ndarray):
        raise InputError("regions: give a list of K per-vertex arrays (one per style), an (n, K) array, "
                         "or one integer label per face")
    else:
        columns = list(value)
    return np.stack([validate_probabilities(c, n_vertices, source=f"region {k + 1}").astype(np.float64)
                     for k, c in enumerate(columns)], axis=1) if columns else np.zeros((n_vertices, 0))


def _hard_weights(P: np.ndarray, threshold: float) -> np.ndarray:
    """(k, K+1) one-hot: the style with the highest p when it reaches ``threshold``, else the base (column 0)."""
    best = np.argmax(P, axis=1)
    claimed = P[np.arange(len(P)), best] >= threshold
    W = np.zeros((len(P), P.shape[1] + 1))
    W[np.arange(len(P)), np.where(claimed, best + 1, 0)] = 1.0
    return W


def _soft_weights(P: np.ndarray) -> np.ndarray:
    """(k, K+1): ``p_k / max(1, sum p)`` per style, the rest to the base."""
    total = P.sum(axis=1, keepdims=True)
    styles = P / np.maximum(total, 1.0)
    return np.concatenate([np.clip(1.0 - styles.sum(axis=1, keepdims=True), 0.0, 1.0), styles], axis=1)


def _label_weights(F: np.ndarray, labels: np.ndarray, n_vertices: int, K: int):
    """Vertex, corner and texel weights for one label per face (module docstring)."""
    one_hot = np.eye(K + 1)[labels + 1]                       # (m, K+1), label -1 -> base
    corner = np.repeat(one_hot[:, None, :], 3, axis=1)
    pairs = np.unique(F.ravel() * (K + 1) + np.repeat(labels, 3) + 1)  # (vertex, class + 1) as 1-D keys
    W = np.zeros((n_vertices, K + 1))
    W[np.divmod(pairs, K + 1)] = 1.0
    unused = W.sum(axis=1) == 0
    W[unused, 0] = 1.0
    W /= W.sum(axis=1, keepdims=True)                          # boundary vertices: mean of their labels

    def texel(fid, bary):
        return one_hot[fid]

    return W, corner, texel, (W[:, 0] < 1).astype(np.float64)


def load_labels(path: str | os.PathLike, n_vertices: int, n_faces: int) -> tuple[np.ndarray, list[str]]:
    """Read an ``hl-segment`` output: its folder, or its ``labels.npy`` / ``labels.json``.

    Returns
    -------
    labels : (m,) int64
        ``k`` for the k-th class other than ``none``, in id order; -1 for ``none``.
    names : list of str
        The classes' names, in that order.

    Raises
    ------
    InputError
        Missing or damaged files, or labels of another mesh.
    """
    path = Path(path)
    folder = path if path.is_dir() else path.parent
    npy, record_path = folder / "labels.npy", folder / "labels.json"
    for needed in (npy, record_path):
        if not needed.is_file():
            raise InputError(f"{path}: not an hl-segment output (no {needed.name} in {folder})")
    try:
        record = json.loads(record_path.read_text(errors="replace"))
        names_by_id = {int(k): str(v) for k, v in record["labels"].items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise InputError(f"{record_path}: not a readable labels.json ({type(exc).__name__})") from None
    counts = (record.get("n_faces"), record.get("n_vertices"))
    if counts != (n_faces, n_vertices) and None not in counts:
        raise InputError(f"{path}: labels of another mesh: they label {counts[0]} faces ({counts[1]} vertices), "
                         f"the input has {n_faces} ({n_vertices})")
    try:
        raw = np.load(npy, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        raise InputError(f"{npy}: not a readable .npy of labels ({type(exc).__name__})") from None
    if raw.shape != (n_faces,) or not np.issubdtype(raw.dtype, np.integer):
        raise InputError(f"{npy}: labels of another mesh: expected {n_faces} integer labels, got shape "
                         f"{raw.shape} ({raw.dtype})")
    ids = sorted(names_by_id)
    if len(raw) and (raw.min() < min(ids, default=0) or raw.max() > max(ids, default=-1)):
        raise InputError(f"{npy}: label ids {raw.min()}..{raw.max()} are not all in labels.json ({ids})")
    kept = [i for i in ids if names_by_id[i] != NONE_NAME]
    remap = np.full(max(ids, default=0) + 1, -1, dtype=np.int64)
    remap[kept] = np.arange(len(kept))
    return remap[raw.astype(np.int64)], [names_by_id[i] for i in kept]


def _regions(hm, args):
    """The regions the options name: K per-vertex arrays, or one label per face."""
    from hl.probabilities import load_probabilities

    given = [name for name, value in (("--runs", args.runs), ("--probabilities", args.probability_files),
                                       ("--labels", args.labels)) if value]
    if len(given) != 1:
        raise InputError("compose needs exactly one region source: --runs R1 R2 ..., --probabilities P1 P2 ... "
                         "or --labels SEG (one region per style)" + (f"; got {' and '.join(given)}" if given else ""))
    if args.labels:
        labels, names = load_labels(args.labels, len(hm.V), len(hm.F))
        if len(names) != len(args.styles):
            raise InputError(f"{_count(len(args.styles), 'style')} but {args.labels} has "
                             f"{_count(len(names), 'class')} ({', '.join(names)}): give one style per class, "
                             "in that order")
        log.info("compose: %s", ", ".join(f"{name} -> {s}" for name, s in zip(names, args.styles)))
        return labels
    if args.runs:
        regions = []
        for run in args.runs:
            # only p is used: the run's mesh and field are not read
            if not Path(run).is_dir():
                raise InputError(f"{run}: no such run directory")
            if not (Path(run) / "probabilities.npy").is_file():
                raise InputError(f"{run}: not a finished highlight run (no probabilities.npy)")
            p = load_probabilities(Path(run) / "probabilities.npy")
            if len(p) != len(hm.V):
                raise InputError(f"{run}: its mesh has {len(p)} vertices, the input {len(hm.V)}; "
                                 "to move a region onto another meshing use `hl-edit transfer --to`")
            regions.append(p)
    else:
        regions = [load_probabilities(path, len(hm.V)) for path in args.probability_files]
    if len(regions) != len(args.styles):
        raise InputError(f"{_count(len(args.styles), 'style')} but {_count(len(regions), 'region')} ({given[0]}): "
                         "give one style per region, in the same order")
    return regions


def _add_arguments(parser) -> None:
    parser.add_argument("--styles", nargs="+", required=True, metavar="S",
                        help="K stylized meshes (any form that `style` takes), in the order of the regions")
    parser.add_argument("--runs", nargs="+", metavar="RUN_DIR", help="K highlight runs, one region each")
    parser.add_argument("--probabilities", nargs="+", dest="probability_files", metavar="P.npy",
                        help="K probability files, one region each (p per vertex of MESH)")
    parser.add_argument("--labels", metavar="SEG", help="an hl-segment output folder (or its labels.npy): "
                                                        "every face takes the style of its class")
    parser.add_argument("--base", metavar="S0", help="what no region claims keeps (default: MESH itself)")
    parser.add_argument("--soft", action="store_true", help="with --runs/--probabilities: blend by p instead "
                                                            "of taking the highest")
    parser.add_argument("--threshold", type=float, default=0.5, metavar="T",
                        help="a vertex is claimed when its highest p reaches T (default %(default)s)")
    add_max_distance_option(parser, "a style")


def _apply(hm, args):
    if args.soft and args.labels:  # before _regions reads the label files
        raise InputError("--soft blends probabilities; labels give every face one style")
    regions = _regions(hm, args)
    return compose(hm, args.styles, regions, base=args.base, soft=args.soft, threshold=args.threshold,
                   max_distance=args.max_distance)


PLUGIN = EditPlugin(
    name="compose",
    summary="several stylized meshes, one region each, in one mesh (--styles S1 S2 ... with --runs/--probabilities/--labels)",
    add_arguments=_add_arguments,
    apply=_apply,
    description="Combine K stylized versions of MESH (--styles, any form that `style` takes) with K regions: "
                "--runs R1 R2 ... or --probabilities P1 P2 ... (each vertex takes the style with the highest p, "
                "or a p-weighted blend with --soft; unclaimed vertices keep --base, default MESH), or --labels SEG "
                "(an hl-segment output: every face takes its class's style, crisp along the cut).",
    uses_look=True,
    own_regions=True,
)
