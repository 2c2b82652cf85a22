"""The JOBS file: one job per row, CSV or JSONL, validated before any work starts.

Columns (a CSV header, or the keys of each JSON object):

``mesh``
    Mesh file; a relative path is relative to the JOBS file's folder.
``object``
    What the mesh is, e.g. ``airplane`` (fills the prompt).
``region`` or ``regions``
    One region to highlight (a ``highlight`` job), or several, separated by
    ``;`` (a ``regions`` job: one highlight per region and then the graph cut,
    as ``hl-segment --regions`` does). In JSONL ``regions`` may be a list.
``prompt`` (instead of ``object`` and ``region``)
    A ``stylize`` job: ``hl stylize MESH --prompt PROMPT`` (``object`` is then
    optional); with ``within``, a highlight run directory of the same mesh or
    a probabilities ``.npy`` file, only inside that region.
``id`` (optional)
    The job's folder under ROOT (default ``<mesh name>-<region(s)>``).
``seed``, ``iterations``, ``preset``, ``clip``, ``up``, ``primary_view`` (optional)
    This job's value of the ``hl highlight`` option of the same name; the
    command line gives the default for every job.
``truth``, ``truth_label`` (optional)
    Ground-truth part labels (one integer per face or per vertex, see
    :mod:`hl.batch.scoring`) and the id or name of the part the region should
    match; for a ``regions`` job one label per region, ``;``-separated.

Rows are numbered as a spreadsheet numbers them: in a CSV file the header is
row 1 and the first job is row 2; in a JSONL file row N is line N. Every
problem is reported as one line naming the file and the row.
"""

from __future__ import annotations

import argparse
import copy
import csv
import difflib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..config import HighlightConfig
from ..errors import InputError

COLUMNS = ("id", "mesh", "object", "region", "regions", "prompt", "within", "seed", "iterations", "preset", "clip",
           "up", "primary_view", "truth", "truth_label")
#: Separates the items of ``regions`` and ``truth_label`` in a CSV cell.
LIST_SEPARATOR = ";"
#: File names that ``hl batch`` writes into ROOT itself, so no job may be called that.
RESERVED_IDS = ("results.csv", "results.jsonl", "iou_by_region.csv")
_SAFE_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,127}")
#: The command-line option each per-job column overrides (argparse attribute names).
_OPTION_COLUMNS = ("seed", "iterations", "preset", "clip", "up", "primary_view")


@dataclass
class Job:
    """One validated row of a JOBS file.

    Attributes
    ----------
    row : int
        Row number in the JOBS file (spreadsheet numbering, see the module docstring).
    id : str
        Name of the job's folder under ROOT.
    kind : str
        ``"highlight"`` (one region), ``"regions"`` (several, then the graph cut) or
        ``"stylize"`` (a prompt).
    mesh : Path
        Absolute path of the mesh file.
    object : str
    regions : list of str
        The region(s) to highlight; one for a ``highlight`` job.
    config : HighlightConfig
        The command line's options with this row's overrides, validated.
    truth : Path or None
        Ground-truth label file.
    truth_labels : list of int or None
        Ground-truth part id per region.
    extra : dict
        Kind-specific settings, JSON-ready, handed to the worker (a ``stylize`` job's
        ``prompt``, its explicit ``iterations`` and ``preset``, and ``within``).
    """

    row: int
    id: str
    kind: str
    mesh: Path
    object: str
    regions: list
    config: HighlightConfig
    truth: Path | None = None
    truth_labels: list | None = None
    extra: dict = field(default_factory=dict)


def read_rows(path: Path) -> list[tuple[int, dict]]:
    """The raw rows of a JOBS file: (row number, {column: value}), blank rows and empty cells left out."""
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".jsonl", ".ndjson"):
        raise InputError(f"{path}: JOBS must be a .csv or .jsonl file (one job per row)")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, expected a JOBS file") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a UTF-8 text file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read file ({exc.strerror or type(exc).__name__})") from None
    rows = _csv_rows(path, text) if suffix == ".csv" else _jsonl_rows(path, text)
    if not rows:
        raise InputError(f"{path}: no jobs in the file")
    return rows


def _check_columns(path: Path, row: int, names) -> None:
    for name in names:
        if name not in COLUMNS:
            close = difflib.get_close_matches(name, COLUMNS, n=1)
            hint = f"did you mean '{close[0]}'? " if close else ""
            raise InputError(f"{path} row {row}: unknown column '{name}' ({hint}columns are {', '.join(COLUMNS)})")


def _csv_rows(path: Path, text: str) -> list[tuple[int, dict]]:
    reader = csv.reader(text.splitlines(keepends=True))
    try:
        header = next(reader)
    except StopIteration:
        return []
    except csv.Error as exc:
        raise InputError(f"{path} row 1: not a valid CSV header ({exc})") from None
    header = [h.strip() for h in header]
    _check_columns(path, 1, [h for h in header if h])
    if "" in header:
        raise InputError(f"{path} row 1: a column has no name")
    for h in header:
        if header.count(h) > 1:
            raise InputError(f"{path} row 1: column '{h}' appears twice")
    rows = []
    while True:
        start = reader.line_num + 1
        try:
            cells = next(reader)
        except StopIteration:
            break
        except csv.Error as exc:
            raise InputError(f"{path} row {start}: not valid CSV ({exc})") from None
        if not any(c.strip() for c in cells):
            continue
        if len(cells) > len(header):
            raise InputError(f"{path} row {start}: {len(cells)} cells but the header names {len(header)} columns "
                             f"(quote cells that contain commas)")
        rows.append((start, {h: c.strip() for h, c in zip(header, cells) if c.strip()}))
    return rows


def _jsonl_rows(path: Path, text: str) -> list[tuple[int, dict]]:
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except ValueError as exc:
            raise InputError(f"{path} row {number}: not valid JSON ({exc})") from None
        if not isinstance(record, dict):
            raise InputError(f"{path} row {number}: expected a JSON object with the job's columns")
        _check_columns(path, number, record)
        rows.append((number, {k: v for k, v in record.items() if v is not None and v != ""}))
    return rows


def _text(value, column: str) -> str:
    if isinstance(value, bool) or not isinstance(value, (str, int, float)):
        raise InputError(f"{column}: expected text, got {json.dumps(value)}")
    return str(value).strip()


def _integer(value, column: str) -> int:
    if isinstance(value, bool) or isinstance(value, float):
        raise InputError(f"{column}: expected an integer, got {value!r}")
    if isinstance(value, int):
        return value
    text = _text(value, column)
    if not re.fullmatch(r"[-+]?[0-9]+", text):
        raise InputError(f"{column}: expected an integer, got '{text}'")
    return int(text)


def _items(value, column: str) -> list:
    """A list cell: a JSON list, or text split at ';'."""
    items = value if isinstance(value, list) else _text(value, column).split(LIST_SEPARATOR)
    items = [_text(v, column) for v in items]
    if not items or any(not v for v in items):
        raise InputError(f"{column}: empty item in '{value}' (separate items with '{LIST_SEPARATOR}')")
    return items


def default_id(mesh: Path, regions) -> str:
    """``<mesh name>-<region>[-<region>...]`` with anything but letters, digits, '.', '_', '-' made '_'."""
    text = re.sub(r"[^A-Za-z0-9._-]+", "_", "-".join([mesh.stem, *regions]))
    return text.strip("._-")[:128] or "job"


def _check_id(job_id: str) -> str:
    if not _SAFE_ID.fullmatch(job_id) or job_id in (".", ".."):
        raise InputError(f"id '{job_id}': use up to 128 letters, digits, '.', '_' or '-' (it names the job's "
                         f"folder), starting with a letter or digit")
    if job_id.lower() in RESERVED_IDS:
        raise InputError(f"id '{job_id}' is the name of a file hl batch writes into ROOT")
    return job_id


def _input_file(value, column: str, base: Path) -> Path:
    path = Path(_text(value, column)).expanduser()
    path = path if path.is_absolute() else base / path
    if not path.exists():
        raise InputError(f"{column} {path}: no such file")
    if not path.is_file():
        raise InputError(f"{column} {path}: not a file")
    return path.resolve()


def _mesh_file(value, base: Path) -> Path:
    from ..mesh import check_input_file

    path = _input_file(value, "mesh", base)
    check_input_file(path)
    if path.suffix.lower() == ".gltf":  # its buffers and textures are other files, which a worker does not get
        raise InputError(f"mesh {path}: a .gltf file refers to other files; convert it to .glb (one file)")
    return path


def _config(defaults: argparse.Namespace, cells: dict, object: str, region: str) -> HighlightConfig:
    from ..cli_options import config_from_args

    options = copy.copy(defaults)
    for column in _OPTION_COLUMNS:
        if column not in cells:
            continue
        value = cells[column]
        if column in ("seed", "iterations"):
            value = _integer(value, column)
        elif column == "primary_view" and isinstance(value, list):
            value = ",".join(_text(v, column) for v in value)
        else:
            value = _text(value, column)
        setattr(options, column, value)
    try:
        config = config_from_args(options, object, region)
    except InputError as exc:
        raise InputError(str(exc).replace("--primary-view", "primary_view")) from None
    from ..normalize import UP_AXES

    if config.up not in UP_AXES:
        raise InputError(f"up '{config.up}': choose from {', '.join(UP_AXES)}")
    return config.validate()


def _job(row: int, cells: dict, base: Path, defaults: argparse.Namespace, truth_cache: dict) -> Job:
    from .kinds import get_kind
    from .scoring import label_id, read_labels

    if "prompt" in cells:
        return _stylize_job(row, cells, base, defaults)
    if "within" in cells:
        raise InputError("within goes with prompt (a stylize job inside a region)")
    for column in ("mesh", "object"):
        if column not in cells:
            raise InputError(f"no {column} (every job needs a mesh and an object, or a mesh and a prompt)")
    if ("region" in cells) == ("regions" in cells):
        raise InputError("give either region (one highlight) or regions (several, then the graph cut), not "
                         + ("both" if "region" in cells else "neither"))
    mesh = _mesh_file(cells["mesh"], base)
    object = _text(cells["object"], "object")
    if "region" in cells:
        kind, regions = "highlight", [_text(cells["region"], "region")]
    else:
        kind, regions = "regions", _items(cells["regions"], "regions")
    config = _config(defaults, cells, object, regions[0])
    job_id = _check_id(_text(cells["id"], "id") if "id" in cells else default_id(mesh, regions))
    job = Job(row, job_id, kind, mesh, object, regions, config)
    if ("truth" in cells) != ("truth_label" in cells):
        raise InputError("truth and truth_label go together (the label file, and which part the region is)")
    if "truth" in cells:
        job.truth = _input_file(cells["truth"], "truth", base)
        if job.truth not in truth_cache:
            truth_cache[job.truth] = read_labels(job.truth)
        wanted = _items(cells["truth_label"], "truth_label") if kind == "regions" else [
            _text(cells["truth_label"], "truth_label")]
        if len(wanted) != len(regions):
            raise InputError(f"truth_label names {len(wanted)} parts for {len(regions)} regions (one per region, "
                             f"separated by '{LIST_SEPARATOR}')")
        job.truth_labels = [label_id(w, job.truth) for w in wanted]
    get_kind(kind).check(job)
    return job


def _stylize_job(row: int, cells: dict, base: Path, defaults: argparse.Namespace) -> Job:
    """A row with ``prompt``: ``hl stylize MESH --prompt PROMPT [--within RUN|FILE]``."""
    from .kinds import get_kind

    for column in ("region", "regions", "truth", "truth_label"):
        if column in cells:
            raise InputError(f"{column} does not go with prompt (a stylize job; its region, if any, is 'within')")
    if "mesh" not in cells:
        raise InputError("no mesh (every job needs a mesh)")
    mesh = _mesh_file(cells["mesh"], base)
    prompt = _text(cells["prompt"], "prompt")
    if not prompt:
        raise InputError("prompt is empty")
    object = _text(cells["object"], "object") if "object" in cells else "object"
    preset = _text(cells["preset"], "preset") if "preset" in cells else None
    options = copy.copy(defaults)
    options.preset = "paper"  # the highlight presets do not apply; the stylize preset goes in extra
    config = _config(options, {k: v for k, v in cells.items() if k != "preset"}, object, "region")
    iterations = _integer(cells["iterations"], "iterations") if "iterations" in cells else defaults.iterations
    extra = {"prompt": prompt, "iterations": iterations, "preset": preset or "paper", "within": None}
    if "within" in cells:
        within = Path(_text(cells["within"], "within")).expanduser()
        within = (within if within.is_absolute() else base / within).resolve()
        if not within.exists():
            raise InputError(f"within {within}: no such run directory or file")
        extra["within"] = str(within)
    job_id = _check_id(_text(cells["id"], "id") if "id" in cells else default_id(mesh, [prompt]))
    job = Job(row, job_id, "stylize", mesh, object, [], config, extra=extra)
    get_kind("stylize").check(job)
    return job


def default_options(argv=()) -> argparse.Namespace:
    """``hl highlight``'s options parsed from ``argv``, e.g. ``default_options(["--clip", "ViT-B-32:openai"])``."""
    from ..cli_common import ArgumentParser
    from ..cli_options import add_highlight_options

    parser = ArgumentParser(prog="hl batch")
    add_highlight_options(parser)
    return parser.parse_args(list(argv))


def load_jobs(path: str | Path, defaults: argparse.Namespace | None = None) -> list[Job]:
    """Read and validate every row of the JOBS file at ``path``.

    Parameters
    ----------
    path : path
        A ``.csv`` or ``.jsonl`` file.
    defaults : argparse.Namespace, optional
        The parsed ``hl highlight`` options (:func:`default_options`), the
        defaults that each row's option columns override (default: none given).

    Returns
    -------
    list of Job
        In file order.

    Raises
    ------
    InputError
        The first problem, as one line naming the file and the row: unknown
        columns, missing files, bad values, duplicate ids.
    """
    path = Path(path)
    defaults = defaults if defaults is not None else default_options()
    base = path.resolve().parent
    jobs: list[Job] = []
    seen: dict[str, int] = {}
    truth_cache: dict = {}
    for row, cells in read_rows(path):
        try:
            job = _job(row, cells, base, defaults, truth_cache)
        except InputError as exc:
            raise InputError(f"{path} row {row}: {exc}") from None
        first = seen.setdefault(job.id.lower(), row)
        if first != row:
            raise InputError(f"{path} row {row}: id '{job.id}' is also row {first}'s (the id names the job's "
                             f"folder; give the rows distinct ids in an 'id' column)")
        jobs.append(job)
    return jobs
