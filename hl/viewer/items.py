"""What ``hl view`` can show, read from disk into one :class:`Item` each.

Four kinds of path are understood:

* a **run directory** of ``hl highlight`` (``config.json`` + ``run.json``): finished, interrupted or
  still running. While it runs, the probabilities come from the field weights in
  ``checkpoint.safetensors`` (written every ``--checkpoint-every`` iterations), the loss curve and
  the snapshots from the checkpoint too; once finished, from ``probabilities.npy`` and ``log.csv``;
* an **hl-segment folder** (``labels.json`` + ``labels.npy`` + ``segmentation.ply``);
* a **mesh with a region riding with it**: an ``hl-edit`` output with its ``.probabilities.npy`` /
  ``.field/`` sidecars, a PLY with the ``highlight`` vertex property, or any mesh with an explicit
  ``--probabilities`` file;
* a **bare mesh** (shown gray, with a warning).

Everything is read with the loaders the other commands use (one validation layer), so a damaged
file fails here with the same one-line message it gets everywhere else.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError

log = logging.getLogger("hl")

RUN = "run"
SEGMENTATION = "segmentation"
MESH = "mesh"
#: A run of ``hl stylize``: its styled mesh (colours on the displaced geometry) and the input beside it.
STYLE = "stylize"

#: Files whose change means a run has moved on (polled by :mod:`hl.viewer.live`).
RUN_WATCHED = ("run.json", "checkpoint.safetensors", "probabilities.npy", "log.csv")


@dataclass
class Item:
    """One thing on screen.

    Attributes
    ----------
    path : Path
        What the user named.
    name : str
        Short label (the folder or file name).
    kind : str
        ``"run"``, ``"segmentation"`` or ``"mesh"``.
    V : (n, 3) float64
        Vertices in the file's coordinates and order.
    F : (m, 3) int64
    up : str
        Axis that points up (the run's ``--up``, else the field's, else ``y``).
    p : (n,) float32 or None
        Probability per vertex (None: a bare mesh or a segmentation, or a run before its first checkpoint).
    config : dict or None
        A run's ``config.json`` as stored (the resolved configuration).
    record : dict or None
        A run's ``run.json`` (status, iterations done, input mesh; a refined run's origin).
    iteration : int
        Iterations behind ``p`` (runs).
    history : list of dict
        Per iteration ``iteration``, ``loss``, ``similarity``, ``seconds`` (runs).
    snapshots : list of (int, (n,) float32)
        Probabilities at some iterations, oldest first; the last one is ``p`` (runs).
    guidance : str or None
        ``"clip"``, ``"target"`` or another guidance's name, when the run recorded it.
    prompt : str or None
    labels : (m,) int64 or None
        Class per face (segmentations).
    label_names : list of str
    label_colors : (K, 3) uint8
    label_share : (K,) float64
        Area share per class.
    colors : (n, 3) uint8 or None
        A stylize run's colour per vertex (``V`` is then its displaced geometry).
    input_V : (n, 3) float64 or None
        A stylize run's input vertices (the geometry before the displacement).
    """

    path: Path
    name: str
    kind: str
    V: np.ndarray
    F: np.ndarray
    up: str = "y"
    p: np.ndarray | None = None
    config: dict | None = None
    record: dict | None = None
    iteration: int = 0
    history: list = field(default_factory=list)
    snapshots: list = field(default_factory=list)
    guidance: str | None = None
    prompt: str | None = None
    labels: np.ndarray | None = None
    label_names: list = field(default_factory=list)
    label_colors: np.ndarray | None = None
    label_share: np.ndarray | None = None
    colors: np.ndarray | None = None
    input_V: np.ndarray | None = None

    @property
    def status(self) -> str | None:
        """A run's status: ``running``, ``interrupted`` or ``complete``."""
        return None if self.record is None else str(self.record.get("status", "unknown"))

    @property
    def running(self) -> bool:
        """True while the optimisation has not written its final outputs."""
        return self.kind in (RUN, STYLE) and self.status == "running"

    @property
    def total_iterations(self) -> int | None:
        if self.config is None:
            return None
        return int(self.config.get("optim", {}).get("iterations", 0))


def load_item(path: str | os.PathLike, probabilities: str | os.PathLike | None = None, up: str | None = None) -> Item:
    """Read whatever ``path`` is (module docstring) into an :class:`Item`.

    Parameters
    ----------
    path : run directory, hl-segment folder or mesh file
    probabilities : .npy, optional
        Per-vertex probabilities for a mesh file (not for folders).
    up : str, optional
        Up axis for meshes that do not record one (default y).

    Raises
    ------
    InputError
        ``path`` is none of these, or one of its files is damaged.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file or folder")
    if path.is_dir():
        if probabilities is not None:
            raise InputError(f"{path}: --probabilities goes with a mesh file, not a folder")
        if (path / "config.json").is_file() and (path / "run.json").is_file():
            from ..run_dir import run_kind

            if run_kind(_read_json(path / "run.json", "run record")) == STYLE:
                return read_stylize_run(path)
            return read_run(path)
        if (path / "labels.json").is_file() and (path / "labels.npy").is_file():
            return read_segmentation(path)
        raise InputError(f"{path}: neither a highlight run (config.json + run.json) nor an hl-segment folder "
                         f"(labels.json + labels.npy)")
    return read_mesh(path, probabilities, up)


def _read_json(path: Path, what: str) -> dict:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, OSError) as exc:
        raise InputError(f"{path}: damaged {what} ({str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__})"
                         ) from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: damaged {what} (not a JSON object)")
    return data


# -- meshes -------------------------------------------------------------------------------------

def read_mesh(path: Path, probabilities=None, up: str | None = None) -> Item:
    """A mesh file and the region riding with it (sidecars, PLY property or ``probabilities``)."""
    from ..highlighted_mesh import load_highlighted, sidecar_paths
    from ..mesh import check_input_file, load_mesh

    check_input_file(path)
    try:
        hm = load_highlighted(path, probabilities)
    except InputError as exc:
        if probabilities is not None or sidecar_paths(path)[0].exists():
            raise
        mesh = load_mesh(path)  # a mesh that does not load is the real error
        log.warning("%s; showing the bare mesh", exc)
        return Item(path, path.name, MESH, mesh.V, mesh.F, up=up or "y")
    meta = hm.field.meta if hm.field is not None else {}
    field_up = hm.field.normalizer.up if hm.field is not None else None
    return Item(path, path.name, MESH, hm.V, hm.F, up=up or field_up or "y", p=hm.p,
                prompt=meta.get("prompt"), guidance=meta.get("guidance"))


# -- segmentations ------------------------------------------------------------------------------

def read_segmentation(folder: Path) -> Item:
    """An hl-segment output folder: geometry, labels per face, class names, colours and shares."""
    from ..mesh import load_mesh

    record = _read_json(folder / "labels.json", "segmentation record")
    if record.get("format") != "hl.segmentation":
        raise InputError(f"{folder / 'labels.json'}: not an hl-segment record")
    mesh_file = folder / "segmentation.ply"
    if not mesh_file.is_file():
        raise InputError(f"{folder}: no segmentation.ply (the segmented geometry) in this folder")
    mesh = load_mesh(mesh_file)
    try:
        labels = np.load(folder / "labels.npy", allow_pickle=False)  # never unpickles
    except (OSError, ValueError, EOFError) as exc:
        raise InputError(f"{folder / 'labels.npy'}: not a readable .npy array ({str(exc).splitlines()[0][:200]})"
                         ) from None
    try:
        names = [str(record["labels"][str(k)]) for k in range(len(record["labels"]))]
    except (KeyError, TypeError, AttributeError):
        raise InputError(f"{folder / 'labels.json'}: damaged segmentation record (labels must map 0..K-1 to names)"
                         ) from None
    if labels.shape != (mesh.n_faces,) or labels.dtype.kind not in "iu":
        raise InputError(f"{folder / 'labels.npy'}: expected one integer per face of segmentation.ply "
                         f"({mesh.n_faces}), got {labels.dtype} {labels.shape}")
    labels = labels.astype(np.int64)
    if labels.size and (labels.min() < 0 or labels.max() >= len(names)):
        raise InputError(f"{folder / 'labels.npy'}: labels outside 0..{len(names) - 1}")
    colors = np.array([_hex_rgb(record.get("colors", {}).get(n), k) for k, n in enumerate(names)], np.uint8)
    share = np.array([float(record.get("area_share", {}).get(n, math.nan)) for n in names])
    return Item(folder, folder.name, SEGMENTATION, mesh.V, mesh.F, labels=labels, label_names=names,
                label_colors=colors.reshape(-1, 3), label_share=share)


def _hex_rgb(text, k: int) -> tuple[int, int, int]:
    try:
        text = str(text).lstrip("#")
        return tuple(int(text[i:i + 2], 16) for i in (0, 2, 4))
    except (ValueError, TypeError):  # no or odd colour: a fixed hue per class
        import colorsys

        r, g, b = colorsys.hsv_to_rgb((k * 0.618033988749895) % 1.0, 0.65, 0.9)
        return round(r * 255), round(g * 255), round(b * 255)


# -- runs ---------------------------------------------------------------------------------------

def read_run(run_dir: Path) -> Item:
    """A highlight run directory, finished or in progress (module docstring)."""
    from ..checkpoint import CHECKPOINT_FILE, read_checkpoint_meta
    from ..config import config_from_dict

    config_dict = _read_json(run_dir / "config.json", "run configuration")
    config = config_from_dict(config_dict).validate()
    record = _read_json(run_dir / "run.json", "run record")
    V, F = _run_geometry(run_dir, record)
    item = Item(run_dir, run_dir.name, RUN, V, F, up=config.up, config=config_dict, record=record,
                prompt=config.prompt)
    done = int(record.get("iterations_done", 0) or 0)
    finished = (run_dir / "probabilities.npy").is_file()
    if finished:
        from ..probabilities import load_probabilities

        item.p = load_probabilities(run_dir / "probabilities.npy", len(V))
        item.iteration = done
        item.history = _read_log(run_dir / "log.csv")
        if (run_dir / "field.json").is_file():
            meta = _read_json(run_dir / "field.json", "field description").get("meta", {})
            item.guidance = meta.get("guidance") if isinstance(meta, dict) else None
    checkpoint = run_dir / CHECKPOINT_FILE
    if checkpoint.is_file():
        try:
            ahead = not finished or read_checkpoint_meta(checkpoint)["iteration"] > done
        except InputError:  # damaged, or being replaced right now: the next poll reads it
            ahead = False
        state = read_checkpoint_state(checkpoint, config, V, with_field=ahead)
        if state is not None and ahead and state.p is not None:
            # the checkpoint is ahead of the outputs: a run in progress (or a resumed one)
            item.p, item.iteration, item.history = state.p, state.iteration, state.history
            item.snapshots = state.snapshots
        elif state is not None:
            item.snapshots = [s for s in state.snapshots if s[0] < item.iteration]
    if item.p is not None and (not item.snapshots or item.snapshots[-1][0] != item.iteration):
        item.snapshots.append((item.iteration, item.p))
    return item


def read_stylize_run(run_dir: Path) -> Item:
    """A stylize run directory: its styled mesh and colours once written (else the input, gray), the input's
    vertices (for the toggle), the loss history, prompt and configuration."""
    from ..mesh import load_mesh
    from ..stylize.config import style_config_from_dict

    config_dict = _read_json(run_dir / "config.json", "run configuration")
    config = style_config_from_dict(config_dict).validate()
    record = _read_json(run_dir / "run.json", "run record")
    source = record.get("mesh")
    if not isinstance(source, str) or not Path(source).is_file():
        raise InputError(f"{run_dir}: its input mesh {source} is gone (the viewer shows it beside the style)")
    mesh = load_mesh(source)
    item = Item(run_dir, run_dir.name, STYLE, mesh.V, mesh.F, up=config.up, config=config_dict, record=record,
                prompt=config.prompt, guidance=record.get("guidance"), input_V=mesh.V)
    if (run_dir / "styled.ply").is_file() and (run_dir / "colors.npy").is_file():
        from ..stylize.outputs import load_stylize_run

        styled = load_stylize_run(run_dir)
        if styled["V"].shape != mesh.V.shape or not np.array_equal(styled["F"], mesh.F):
            raise InputError(f"{run_dir}: styled.ply does not have its input mesh's vertices and faces")
        item.V, item.colors = styled["V"], np.round(np.clip(styled["colors"], 0, 1) * 255).astype(np.uint8)
        item.iteration = int(record.get("iterations_done", 0) or 0)
        item.history = _read_log(run_dir / "log.csv")
    return item


def _run_geometry(run_dir: Path, record: dict) -> tuple[np.ndarray, np.ndarray]:
    """The run's mesh: ``highlight.ply`` once written, else the input mesh that ``run.json`` names."""
    from ..mesh import load_mesh

    if (run_dir / "highlight.ply").is_file():
        mesh = load_mesh(run_dir / "highlight.ply")
    else:
        source = record.get("mesh")
        if not isinstance(source, str):
            raise InputError(f"{run_dir}: this run in progress was not made from a mesh file; its geometry "
                             f"appears (as highlight.ply) when it finishes")
        if not Path(source).is_file():
            raise InputError(f"{run_dir}: its input mesh {source} is gone")
        mesh = load_mesh(source)
    n = record.get("n_vertices")
    if isinstance(n, int) and n != mesh.n_vertices:
        raise InputError(f"{run_dir}: run.json records {n} vertices but the mesh has {mesh.n_vertices}")
    return mesh.V, mesh.F


def _read_log(path: Path) -> list:
    if not path.is_file():
        return []
    rows = []
    try:
        with open(path, newline="", encoding="utf-8") as f:
            for row in csv.DictReader(f):
                rows.append({"iteration": int(row["iteration"]), "loss": float(row["loss"]),
                             "similarity": float(row["similarity"]), "seconds": float(row["seconds"])})
    except (OSError, KeyError, TypeError, ValueError) as exc:
        log.warning("%s: unreadable log (%s); no loss curve", path, exc)
        return []
    return rows


@dataclass
class CheckpointState:
    """What a checkpoint says about a run in progress.

    Attributes
    ----------
    iteration : int
    history : list of dict
    snapshots : list of (int, (n,) float32)
    p : (n,) float32 or None
        The field of the checkpoint evaluated at every vertex (only when asked for).
    """

    iteration: int
    history: list
    snapshots: list
    p: np.ndarray | None


def read_checkpoint_state(path: Path, config, V: np.ndarray, with_field: bool = True) -> CheckpointState | None:
    """Iteration, loss history, snapshots and (``with_field``) current probabilities of a checkpoint.

    Returns None when the file is damaged or mid-replacement (the live view retries at its next poll).
    The field is rebuilt from the checkpoint's ``field.*`` tensors in the frame the run trains in
    (``Normalizer.fit(V, config.up)``, as :class:`~hl.highlighter.Highlighter` does).
    """
    from safetensors import safe_open

    from ..checkpoint import read_checkpoint_meta
    from ..probabilities import validate_probabilities

    try:
        meta = read_checkpoint_meta(path)
        with safe_open(str(path), framework="pt") as f:
            keys = set(f.keys())
            snapshots = []
            for i, it in enumerate(meta["snapshot_iterations"]):
                values = f.get_tensor(f"snapshot.{i}").numpy()
                snapshots.append((int(it), validate_probabilities(values, len(V), f"{path} (snapshot {i})")))
            weights = {k[6:]: f.get_tensor(k) for k in keys if k.startswith("field.")} if with_field else None
    except (InputError, OSError, KeyError) as exc:
        log.debug("%s: not readable now (%s)", path, exc)
        return None
    p = _field_values(weights, config, V, path) if with_field else None
    return CheckpointState(int(meta["iteration"]), list(meta["history"]), snapshots, p)


def _field_values(weights: dict, config, V: np.ndarray, path: Path) -> np.ndarray | None:
    from ..field import FieldMLP, HighlightField
    from ..normalize import Normalizer

    mlp = FieldMLP(config.field.width, config.field.depth)
    try:
        mlp.load_state_dict(weights)
    except RuntimeError as exc:
        log.debug("%s: field weights do not fit the run's config (%s)", path, str(exc).splitlines()[0])
        return None
    field = HighlightField(mlp.eval(), Normalizer.fit(V, config.up))
    return np.clip(field.query(V), 0.0, 1.0).astype(np.float32)


def watched_stamp(item: Item) -> tuple:
    """(name, mtime, size) of the files whose change means ``item`` should be read again."""
    if item.kind != RUN:
        return ()
    stamp = []
    for name in RUN_WATCHED:
        try:
            st = (item.path / name).stat()
            stamp.append((name, st.st_mtime_ns, st.st_size))
        except OSError:
            stamp.append((name, None, None))
    return tuple(stamp)
