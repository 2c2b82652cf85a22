"""What a kind of batch job is, and how ``hl batch`` finds the kinds.

A :class:`JobKind` says how to run one job in a worker (:attr:`JobKind.run`,
given a :class:`Work`) and how the driver reads the finished folder back
(:attr:`JobKind.summarize`, :attr:`JobKind.probabilities`). Kinds are found
through the entry-point group ``hl.batch_jobs``; the built-ins register the
way a third-party package would::

    [project.entry-points."hl.batch_jobs"]
    highlight = "hl.batch.highlight_job:HIGHLIGHT"
    regions = "segmentation.batch_job:REGIONS"
    stylize = "hl.batch.stylize_job:STYLIZE"

so that ``hl`` runs ``regions`` jobs without importing ``segmentation``.
A row with ``region`` is a ``highlight`` job, a row with ``regions`` a
``regions`` job, a row with ``prompt`` a ``stylize`` job.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from importlib.metadata import entry_points
from pathlib import Path
from typing import TYPE_CHECKING, Callable

from ..errors import InputError

if TYPE_CHECKING:  # keep `hl --help` free of torch
    from ..config import HighlightConfig
    from .jobs import Job

#: Entry-point group that holds every job kind.
ENTRY_POINT_GROUP = "hl.batch_jobs"


@dataclass
class Work:
    """One job as a worker sees it: local files only (nothing is shared with the driver).

    Attributes
    ----------
    mesh : Path
        The worker's copy of the job's mesh (same file name as the original).
    mesh_source : str
        The mesh's absolute path on the driver's machine: what the outputs record.
    out : Path
        The worker's folder to fill. When an interrupted job continues, it
        holds that job's files (checkpoints included).
    out_source : str
        The job's folder under ROOT on the driver's machine (as ``-o ROOT/<id>`` would be given).
    config : HighlightConfig
        Resolved from the command line and the job's row; ``region`` is the first region.
    object : str
    regions : list of str
    stop_requested : callable () -> bool
        True once the driver asked the job to stop (check between stages;
        the optimisation loop itself is told through its signal handler).
    extra : dict
        The job's kind-specific settings (:attr:`hl.batch.jobs.Job.extra`); files it names
        arrive as bytes in ``extra_files`` ({name: bytes}).
    """

    mesh: Path
    mesh_source: str
    out: Path
    out_source: str
    config: "HighlightConfig"
    object: str
    regions: list
    stop_requested: Callable[[], bool]
    extra: dict = field(default_factory=dict)
    extra_files: dict = field(default_factory=dict)


def _no_check(job: "Job") -> None:
    return None


@dataclass(frozen=True)
class JobKind:
    """One kind of batch job.

    Attributes
    ----------
    name : str
        As in ``results.csv``'s ``kind`` column (must equal the entry-point name).
    summary : str
        One line for the documentation and ``--dry-run``.
    run : callable(Work) -> None
        Runs in the worker: fill ``work.out`` with exactly what the equivalent
        single command writes. Raise :class:`KeyboardInterrupt` (e.g.
        :class:`hl.Interrupted`) when stopped, with a resumable state left in
        ``work.out``; any other exception marks the job failed.
    summarize : callable(Path) -> dict
        Runs in the driver on a finished folder: ``iterations``, ``similarity``
        (final CLIP similarity) and ``region_share`` (share of vertices with
        p >= 0.5), each None where it does not apply, plus anything else
        worth a column in ``results.jsonl``.
    probabilities : callable(Path) -> dict of str -> (n,) float32
        Region -> per-vertex probabilities of a finished folder, for scoring.
    check : callable(Job) -> None
        Driver, before any work: kind-specific validation (raise InputError).
    labelling : callable(Path) -> (face labels (m,), vertex labels (n,), names), optional
        A finished folder's segmentation, for kinds that make one (scored per class too).
    files : callable(Job) -> dict of str -> bytes, optional
        Driver: files of the driver's machine the job needs besides its mesh (no shared
        file system), handed to the worker as ``Work.extra_files``.
    files_sha256 : callable(Job) -> dict of str -> str, optional
        Driver: the SHA-256 (hex) of each of those files, for the job's identity; a kind
        that knows them without building the bytes again gives them here (default: hash
        what ``files`` returns).
    file_settings : tuple of str
        Keys of ``Job.extra`` that name such a file (a stylize job's ``within``). A job's
        identity keeps the file's SHA-256, not its path, as it keeps the mesh's: moving
        the file does not make a finished job "made with other settings".
    """

    name: str
    summary: str
    run: Callable[[Work], None]
    summarize: Callable[[Path], dict]
    probabilities: Callable[[Path], dict]
    check: Callable[["Job"], None] = _no_check
    labelling: Callable[[Path], tuple] | None = None
    files: Callable[["Job"], dict] | None = None
    files_sha256: Callable[["Job"], dict] | None = None
    file_settings: tuple[str, ...] = ()


@lru_cache(maxsize=1)
def discover() -> dict[str, JobKind]:
    """Every kind registered under ``hl.batch_jobs`` (one that fails to load is left out)."""
    found: dict[str, JobKind] = {}
    for ep in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
        if ep.name in found:  # the same distribution seen twice on sys.path
            continue
        try:
            kind = ep.load()
        except ImportError:  # e.g. the package that provides it is not installed
            continue
        if not isinstance(kind, JobKind) or kind.name != ep.name:
            raise TypeError(f"entry point {ep.name} = {ep.value} is not a JobKind named '{ep.name}'")
        found[ep.name] = kind
    return found


def get_kind(name: str) -> JobKind:
    """The kind called ``name``; InputError when it is not installed."""
    kind = discover().get(name)
    if kind is None:
        raise InputError(f"{name} jobs are not available here (no '{name}' in the entry-point group "
                         f"{ENTRY_POINT_GROUP}; is hl installed with pip install -e .?)")
    return kind
