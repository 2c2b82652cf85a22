"""Scoring a highlight against ground-truth part labels: IoU at p >= 0.5.

The per-part IoU protocol of zero-shot mesh segmentation papers (SATR and
others): the region is the set of elements whose probability is at least
0.5, the truth is the set labelled with the part's id, and

    IoU = |predicted ∩ truth| / |predicted ∪ truth|

counted over **faces** when the label file holds one label per face (a face's
probability is the mean of its three vertices', as the graph cut uses) and
over **vertices** when it holds one per vertex. An IoU whose union is empty
(the part is absent and nothing was predicted) is undefined: NaN, left out
of means.

Label files: one integer per line (``.txt``, ``.seg``, ``.labels``, or any
other text; ``.gz`` for gzip), or a 1-D integer ``.npy``. Part names for
``truth_label`` come from ``label_names.json`` beside the label file, a JSON
object mapping each id to its name (``{"0": "body", "1": "wing"}``).
"""

from __future__ import annotations

import gzip
import json
import re
from pathlib import Path

import numpy as np

from ..errors import InputError

#: A region is the set of elements with p >= THRESHOLD.
THRESHOLD = 0.5
NAMES_FILE = "label_names.json"


def read_labels(path: str | Path) -> np.ndarray:
    """The integer labels in ``path`` (see module docstring) as (k,) int64."""
    path = Path(path)
    try:
        if path.suffix.lower() == ".npy":
            values = np.load(path, allow_pickle=False)
            if values.ndim != 1 or values.dtype.kind not in "iu":
                raise ValueError(f"expected a 1-D integer array, got {values.dtype} with shape {values.shape}")
            return values.astype(np.int64)
        raw = gzip.decompress(path.read_bytes()) if path.suffix.lower() == ".gz" else path.read_bytes()
        tokens = raw.decode("utf-8").split()
    except (OSError, ValueError, EOFError) as exc:  # also gzip.BadGzipFile, UnicodeDecodeError
        raise InputError(f"truth {path}: cannot read labels ({str(exc).splitlines()[0][:200]})") from None
    for number, token in enumerate(tokens, start=1):
        if not re.fullmatch(r"-?[0-9]+", token):
            raise InputError(f"truth {path}: label {number} is '{token[:40]}', expected an integer")
    if not tokens:
        raise InputError(f"truth {path}: holds no labels")
    return np.array([int(t) for t in tokens], dtype=np.int64)


def label_names(path: str | Path) -> dict[int, str]:
    """id -> part name from the ``label_names.json`` beside the label file at ``path`` ({} without one)."""
    names_file = Path(path).with_name(NAMES_FILE)
    if not names_file.is_file():
        return {}
    try:
        data = json.loads(names_file.read_text(encoding="utf-8"))
        return {int(k): str(v) for k, v in data.items()}
    except (OSError, ValueError, AttributeError) as exc:
        raise InputError(f"{names_file}: expected a JSON object of id -> part name ({exc})") from None


def label_id(value: str, truth: str | Path) -> int:
    """The part id that ``value`` (an integer, or a name from ``label_names.json``) means for ``truth``."""
    if re.fullmatch(r"-?[0-9]+", value.strip()):
        return int(value)
    names = label_names(truth)
    for k, name in names.items():
        if name.lower() == value.strip().lower():
            return k
    if not names:
        raise InputError(f"truth_label '{value}': not an integer, and there is no {NAMES_FILE} beside {truth} "
                         f"to look names up in")
    raise InputError(f"truth_label '{value}': no part of that name in {Path(truth).with_name(NAMES_FILE)} "
                     f"(parts: {', '.join(f'{k} {n}' for k, n in sorted(names.items()))})")


def iou(predicted: np.ndarray, truth: np.ndarray) -> float:
    """|a ∩ b| / |a ∪ b| of two boolean masks of the same length; NaN when the union is empty."""
    predicted, truth = np.asarray(predicted, bool), np.asarray(truth, bool)
    union = int(np.count_nonzero(predicted | truth))
    return float(np.count_nonzero(predicted & truth) / union) if union else float("nan")


def per_face(labels: np.ndarray, n_vertices: int, n_faces: int, truth: str | Path = "truth") -> bool:
    """Whether ``labels`` label faces (True) or vertices (False); InputError when they fit neither."""
    if len(labels) == n_faces and len(labels) != n_vertices:
        return True
    if len(labels) == n_vertices and len(labels) != n_faces:
        return False
    if len(labels) == n_faces:
        raise InputError(f"truth {truth}: the mesh has as many faces as vertices ({n_faces}), so it is not "
                         f"clear which the labels are for")
    raise InputError(f"truth {truth}: {len(labels)} labels, but the mesh has {n_faces} faces and "
                     f"{n_vertices} vertices")


def region_iou(p: np.ndarray, F: np.ndarray, labels: np.ndarray, part: int, truth: str | Path = "truth",
               threshold: float = THRESHOLD) -> float:
    """IoU of the region ``p >= threshold`` with the part labelled ``part``.

    Parameters
    ----------
    p : (n,) float
        Per-vertex probabilities.
    F : (m, 3) int
        Faces (face probability = mean of its vertices').
    labels : (m,) or (n,) int
        Ground truth per face or per vertex.
    part : int
    truth : path, optional
        Named in error messages.

    Returns
    -------
    float in [0, 1], or NaN when neither the region nor the part exists.
    """
    p, F = np.asarray(p, np.float64), np.asarray(F, np.int64)
    if per_face(labels, len(p), len(F), truth):
        return iou(p[F].mean(axis=1) >= threshold, labels == part)
    return iou(p >= threshold, labels == part)


def labelling_iou(face_labels: np.ndarray, vertex_labels: np.ndarray, k: int, labels: np.ndarray, part: int,
                  truth: str | Path = "truth") -> float:
    """IoU of class ``k`` of a segmentation (per face and per vertex) with the part labelled ``part``."""
    face_labels, vertex_labels = np.asarray(face_labels), np.asarray(vertex_labels)
    if per_face(labels, len(vertex_labels), len(face_labels), truth):
        return iou(face_labels == k, labels == part)
    return iou(vertex_labels == k, labels == part)
