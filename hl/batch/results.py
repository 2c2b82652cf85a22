"""The results table: ``results.csv`` and ``results.jsonl``, and the mean IoU per region name.

One row per finished job, in JOBS order. ``results.csv`` has the columns of
:data:`CSV_COLUMNS`:

``id``, ``kind``, ``status``
    status is ``done``, ``failed`` or ``interrupted`` (resumable: run the command again).
``seconds``
    Time the job spent in its worker (summed over an interrupted job's parts).
``iterations``, ``similarity``, ``region_share``
    Iterations run (summed over a ``regions`` job's highlights), final CLIP
    similarity (their mean), share of vertices with p >= 0.5 (``highlight`` jobs).
``iou``
    With ground truth: IoU at p >= 0.5 (a ``regions`` job: the mean over its regions).
``output``, ``error``
    The job's folder, and for a failure its one-line reason (the traceback is in ``<id>/batch.log``).

``results.jsonl`` holds the same and more per job (row, mesh, prompt,
attempts, worker, per-region scores). Both are rewritten atomically.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

from ..atomic import write_text_atomic

CSV_COLUMNS = ("id", "kind", "status", "seconds", "iterations", "similarity", "region_share", "iou", "output",
               "error")
RESULTS_CSV = "results.csv"
RESULTS_JSONL = "results.jsonl"
MEANS_CSV = "iou_by_region.csv"


def _finite(x):
    return None if x is None or (isinstance(x, float) and not math.isfinite(x)) else x


def result_row(job, record: dict, output: str) -> dict:
    """The results row of ``job`` from its record (see :mod:`hl.batch.store`)."""
    summary = record.get("summary") or {}
    scores = record.get("scores") or {}
    row = {"id": job.id, "kind": job.kind, "status": record["status"], "seconds": record.get("seconds"),
           "iterations": summary.get("iterations"), "similarity": summary.get("similarity"),
           "region_share": summary.get("region_share"), "iou": _finite(scores.get("iou")), "output": output,
           "error": record.get("error")}
    row.update({"row": job.row, "mesh": str(job.mesh), "object": job.object, "regions": list(job.regions),
                "attempts": record.get("attempts"), "worker": record.get("worker")})
    extra = {k: v for k, v in summary.items() if k not in row}
    if extra:
        row["details"] = extra
    if scores:
        row["scores"] = scores
    return row


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def _write_csv(path: Path, columns, rows: list[dict]) -> None:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_cell(row.get(c)) for c in columns])
    write_text_atomic(path, buffer.getvalue())


def write_results(root: Path, rows: list[dict]) -> None:
    """Rewrite ``ROOT/results.csv`` and ``ROOT/results.jsonl`` (atomically)."""
    _write_csv(Path(root) / RESULTS_CSV, CSV_COLUMNS, rows)
    write_text_atomic(Path(root) / RESULTS_JSONL, "".join(json.dumps(r) + "\n" for r in rows))


def region_means(rows: list[dict]) -> list[dict]:
    """Mean IoU per region name over the scored, finished jobs, sorted by name.

    Returns
    -------
    list of dict
        ``region``, ``jobs`` (how many scores), ``mean_iou``, and, where
        ``regions`` jobs scored their graph cut too, ``mean_cut_iou``.
    """
    by_region: dict[str, dict[str, list]] = {}
    for row in rows:
        if row["status"] != "done":
            continue
        for region, score in (row.get("scores") or {}).get("regions", {}).items():
            entry = by_region.setdefault(region, {"iou": [], "cut_iou": []})
            for key in ("iou", "cut_iou"):
                if _finite(score.get(key)) is not None:
                    entry[key].append(score[key])
    means = []
    for region in sorted(by_region):
        entry = by_region[region]
        mean = {"region": region, "jobs": len(entry["iou"]),
                "mean_iou": sum(entry["iou"]) / len(entry["iou"]) if entry["iou"] else None}
        if entry["cut_iou"]:
            mean["mean_cut_iou"] = sum(entry["cut_iou"]) / len(entry["cut_iou"])
        means.append(mean)
    return means


def write_region_means(root: Path, means: list[dict]) -> None:
    """Rewrite ``ROOT/iou_by_region.csv`` (atomically)."""
    _write_csv(Path(root) / MEANS_CSV, ("region", "jobs", "mean_iou", "mean_cut_iou"), means)


def format_table(rows: list[dict], columns=None) -> str:
    """Rows (dicts) as a Markdown table."""
    columns = list(columns or rows[0])
    cells = [[_cell(r.get(c)) if not isinstance(r.get(c), float) else f"{r[c]:.3f}" for c in columns] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(columns)]
    lines = ["| " + " | ".join(c.ljust(w) for c, w in zip(columns, widths)) + " |",
             "|" + "|".join("-" * (w + 2) for w in widths) + "|"]
    lines += ["| " + " | ".join(v.ljust(w) for v, w in zip(row, widths)) + " |" for row in cells]
    return "\n".join(lines)
