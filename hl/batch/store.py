"""The batch's ROOT folder: one folder per job, each installed whole or not at all.

::

    ROOT/
      results.csv, results.jsonl   one row per finished job (hl.batch.results)
      iou_by_region.csv            mean IoU per region name, with ground truth
      <id>/                        the job's run directory (or hl-segment folder), plus
        batch.json                 its record: status, seconds, attempts, settings, summary, scores
        batch.log                  its captured messages; for a failure, the traceback

A job's files arrive from its worker as bytes. :meth:`Store.install` writes
them with ``batch.json`` into a temporary sibling ``ROOT/.<id>.tmp-*`` and
renames that onto ``ROOT/<id>``, so a crash (of a worker, of the driver, of
the machine) never leaves a half-written job folder; leftovers of an
interrupted installation are tidied by :meth:`Store.open` on the next run.
The records are what a re-run plans from: a finished job is skipped, an
interrupted one continues from its files, a failed one runs again.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
import uuid
from pathlib import Path

from ..atomic import check_output_dir, write_bytes_atomic
from ..errors import InputError
from .worker import LOG_FILE, read_folder, safe_relative

RECORD_FILE = "batch.json"
FORMAT = "hl.batch.job"
VERSION = 1
_LOCK_FILE = ".hl-batch.lock"
#: Settings that change how a job runs, not what it computes: a re-run may differ in them.
_EXECUTION_SETTINGS = ("threads", "device")


def job_settings(job, mesh_sha256: str) -> dict:
    """What decides a job's result, as its record keeps it (``batch.json``'s ``settings``).

    Kind, mesh bytes (SHA-256), object and regions, the configuration (not threads,
    device or checkpoint interval), the kind's own settings (a stylize job's prompt,
    preset and iterations) and the SHA-256 of each file the kind hands the worker
    besides the mesh (``within``'s region; like the mesh's, its path does not count).
    """
    from .kinds import get_kind

    kind = get_kind(job.kind)
    if kind.files_sha256 is not None:
        files_sha256 = kind.files_sha256(job)
    else:
        files = kind.files(job) if kind.files is not None else {}
        files_sha256 = {name: hashlib.sha256(data).hexdigest() for name, data in files.items()}
    return _settings(job.kind, mesh_sha256, job.object, job.regions, job.config, job.extra, files_sha256)


def recorded_settings(recorded: dict) -> dict:
    """A record's settings as :func:`job_settings` would write them today, to compare with a job's.

    The recorded config is read back as ``--resume`` reads a run's ``config.json``
    (``config_from_dict``): a setting that the record predates takes the value its runs
    computed with, so adding a setting does not make every finished job of an older batch
    "made with other settings". Records from before the kind's own settings and files
    were kept read as having none: right for highlight and regions jobs, and a stylize
    job's cannot be checked, so it differs. A record that cannot be read so (another
    version's) is returned as it stands.
    """
    from ..config import config_from_dict

    try:
        return _settings(recorded["kind"], recorded["mesh_sha256"], recorded["object"], recorded["regions"],
                         config_from_dict(recorded["config"]), recorded.get("extra", {}),
                         recorded.get("files_sha256", {}))
    except (KeyError, TypeError, ValueError, InputError):
        return recorded


def _settings(kind: str, mesh_sha256: str, object: str, regions, config, extra: dict, files_sha256: dict) -> dict:
    from ..config import config_to_dict
    from .kinds import get_kind

    # a file's path goes; its bytes count through files_sha256 (records that kept the path read the same)
    extra = {k: v for k, v in extra.items() if k not in get_kind(kind).file_settings}
    config = config_to_dict(config)
    for key in _EXECUTION_SETTINGS:
        config.pop(key, None)
    config["optim"].pop("checkpoint_every", None)
    settings = {"kind": kind, "mesh_sha256": mesh_sha256, "object": object, "regions": list(regions),
                "config": config, "extra": extra, "files_sha256": dict(files_sha256)}
    return json.loads(json.dumps(settings))  # as batch.json holds it (tuples become lists)


def differences(old: dict, new: dict, prefix: str = "") -> list[str]:
    """Dotted names of the settings that differ between two :func:`job_settings` dicts."""
    out = []
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key), new.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            out += differences(a, b, f"{prefix}{key}.")
        elif a != b:
            out.append(prefix + key)
    return out


class Store:
    """The job folders under ``root`` and their records.

    Parameters
    ----------
    root : path
        ROOT (``-o``); created by :meth:`open` if missing.
    """

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        self._lock = None

    def check(self) -> None:
        """Raise InputError unless ROOT is, or can be made, a writable folder (touches nothing)."""
        if self.root.exists() and not self.root.is_dir():
            raise InputError(f"{self.root}: exists and is not a folder (-o ROOT is where the job folders go)")
        check_output_dir(self.root)  # missing folders are made by open()

    def open(self) -> None:
        """Create ROOT, take its lock (one ``hl batch`` at a time), tidy interrupted installations."""
        self.root.mkdir(parents=True, exist_ok=True)
        try:
            import fcntl
        except ImportError:  # not POSIX: no lock
            fcntl = None
        if fcntl is not None:
            self._lock = open(self.root / _LOCK_FILE, "w")
            try:
                fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                self._lock.close()
                self._lock = None
                raise InputError(f"{self.root}: another hl batch is running on this folder") from None
        for leftover in self.root.glob(".*.old-*"):  # the driver died between the two renames of install()
            target = self.root / leftover.name[1:].rsplit(".old-", 1)[0]
            if target.exists():
                shutil.rmtree(leftover, ignore_errors=True)
            else:
                leftover.rename(target)
        for leftover in self.root.glob(".*.tmp-*"):
            shutil.rmtree(leftover, ignore_errors=True)

    def close(self) -> None:
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def folder(self, job_id: str) -> Path:
        return self.root / job_id

    def record(self, job_id: str) -> dict | None:
        """The job's record, or None when it has no folder yet.

        Raises
        ------
        InputError
            The folder exists but was not made by ``hl batch`` (or its record is damaged).
        """
        folder = self.folder(job_id)
        if not folder.exists() or (folder.is_dir() and not any(folder.iterdir())):
            return None
        path = folder / RECORD_FILE
        try:
            record = json.loads(path.read_text(encoding="utf-8"))
            if not isinstance(record, dict) or record.get("format") != FORMAT:
                raise ValueError("not an hl batch job record")
        except (OSError, ValueError) as exc:
            what = "was not made by hl batch" if not path.exists() else f"has a damaged {RECORD_FILE} ({exc})"
            raise InputError(f"{folder}: {what}; move it away or choose another -o") from None
        return record

    def previous_files(self, job_id: str) -> dict[str, bytes]:
        """The job folder's files (its record and log left out): what an interrupted job continues from."""
        files = read_folder(self.folder(job_id))
        return {k: v for k, v in files.items() if k not in (RECORD_FILE, LOG_FILE)}

    def install(self, job_id: str, files: dict[str, bytes], log: str, describe) -> dict:
        """Make ``ROOT/<id>`` hold exactly ``files`` plus its log and record, atomically.

        Parameters
        ----------
        files : dict of relative path -> bytes
        log : str
            Written as ``batch.log``.
        describe : callable(Path) -> dict
            Called on the staged folder; returns the record (written as ``batch.json``).

        Returns
        -------
        dict
            The record.
        """
        token = uuid.uuid4().hex[:8]
        staged = self.root / f".{job_id}.tmp-{token}"
        try:
            staged.mkdir()
            for name, data in files.items():
                path = Path(staged, *safe_relative(name).parts)
                path.parent.mkdir(parents=True, exist_ok=True)
                write_bytes_atomic(path, data)
            write_bytes_atomic(staged / LOG_FILE, log.encode("utf-8"))
            record = {"format": FORMAT, "version": VERSION, **describe(staged),
                      "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
            write_bytes_atomic(staged / RECORD_FILE, json.dumps(record, indent=2).encode("utf-8"))
            target = self.folder(job_id)
            old = self.root / f".{job_id}.old-{token}"
            if target.exists():
                target.rename(old)
            staged.rename(target)
            shutil.rmtree(old, ignore_errors=True)
            return record
        finally:
            if staged.exists():
                shutil.rmtree(staged, ignore_errors=True)
