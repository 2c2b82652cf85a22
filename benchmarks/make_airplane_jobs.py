#!/usr/bin/env python
"""A JOBS file for the labelled airplanes: text-prompt quality, measured by IoU, in one command.

``../shared/data/labelled/airplanes`` holds L-PSB airplanes (Kalogerakis et
al. 2010) with one *named* part label per face (``label_names.json``: body,
wing, stabilizer, rudder, engine). This writes one ``hl batch`` job per
(mesh, part present on it): object ``airplane``, region = the part's name
(without the ``airplane_`` prefix), ground truth = the mesh's face labels and
that part's id. With ``--segmentation`` it writes one ``regions`` job per
mesh instead (every part it has, then the graph cut).

The meshes' orientation varies; the up axis of each job is guessed as the
axis of least extent (an airplane is flat: wingspan and length are large,
height is small). Its sign cannot be guessed; the views' elevations spread
over both hemispheres anyway.

Then, once CLIP weights are present::

    python benchmarks/make_airplane_jobs.py -o airplanes.jsonl
    hl batch airplanes.jsonl -o runs/airplanes --clip ViT-L-14:openai

and ``runs/airplanes/iou_by_region.csv`` holds the mean IoU (p >= 0.5) per part.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "labelled" / "airplanes"
PREFIX = "airplane_"


def _up_axis(mesh: Path) -> str:
    from hl.mesh import load_mesh

    V = load_mesh(mesh).V
    return "xyz"[int(np.argmin(np.ptp(V, axis=0)))]


def airplane_jobs(folder: Path, segmentation: bool = False) -> list[dict]:
    """The JOBS rows (dicts) for every ``model*.off`` in ``folder`` with its ``.face_labels.txt``."""
    names = {int(k): v for k, v in json.loads((folder / "label_names.json").read_text()).items()}
    rows = []
    for mesh in sorted(folder.glob("model*.off"), key=lambda p: int(p.stem[5:]) if p.stem[5:].isdigit() else 0):
        truth = mesh.with_suffix(".face_labels.txt")
        if not truth.is_file():
            continue
        present = sorted(set(np.loadtxt(truth, dtype=np.int64).tolist()) & set(names))
        parts = [(k, names[k][len(PREFIX):] if names[k].startswith(PREFIX) else names[k]) for k in present]
        common = {"mesh": str(mesh), "object": "airplane", "up": _up_axis(mesh), "truth": str(truth)}
        if segmentation:
            rows.append({"id": f"{mesh.stem}-parts", **common, "regions": [p for _, p in parts],
                         "truth_label": ";".join(str(k) for k, _ in parts)})
        else:
            rows += [{"id": f"{mesh.stem}-{part}", **common, "region": part, "truth_label": str(k)}
                     for k, part in parts]
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("-o", "--output", default="airplanes.jsonl", help="JOBS file to write (default %(default)s)")
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="the airplanes folder (default %(default)s)")
    parser.add_argument("--segmentation", action="store_true",
                        help="one regions job per mesh (all its parts, then the graph cut) instead of one job per part")
    args = parser.parse_args(argv)
    if not (args.data / "label_names.json").is_file():
        print(f"{args.data}: no labelled airplanes there (label_names.json missing)", file=sys.stderr)
        return 2
    rows = airplane_jobs(args.data, args.segmentation)
    from hl.atomic import write_text_atomic

    write_text_atomic(args.output, "".join(json.dumps(r) + "\n" for r in rows))
    meshes = len({r["mesh"] for r in rows})
    print(f"wrote {args.output}: {len(rows)} jobs on {meshes} meshes; run them with:\n"
          f"  hl batch {args.output} -o runs/airplanes --clip ViT-L-14:openai")
    return 0


if __name__ == "__main__":
    sys.exit(main())
