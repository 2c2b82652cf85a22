"""``hl view``: open runs, segmentations and edited meshes in the browser.

::

    hl view runs/cow-hat                       # a run (finished, or still running: it updates live)
    hl view runs/cow-hat runs/cow-hat-refined-1   # several, side by side or one at a time
    hl view seg/                               # an hl-segment folder
    hl view out.ply                            # an hl-edit output with its sidecars
    hl view dog.obj --probabilities p.npy      # any mesh with per-vertex probabilities

Nothing heavy is imported here: ``hl --help`` reads this module.
"""

from __future__ import annotations

import argparse
from pathlib import Path

DESCRIPTION = """\
Look at results in a local web page (viser; works offline): the highlight with a live threshold,
a colormap of p, segmentation parts with a legend, the run's prompt, config and loss curve, its
primary and sampled cameras, the optimisation snapshots on a scrubber, and runs in progress as
they are written. Click vertices "in" or "out" and press Refine to continue the optimisation with
them (a new run directory <run>-refined-<k> beside the source). Export the mask at the current
threshold as .npy, as a PLY, or as the selected submesh.

PATH: run directories, hl-segment folders, or mesh files (an hl-edit output with its
.probabilities.npy / .field sidecars, a PLY with a 'highlight' property, or any mesh with
--probabilities)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ..normalize import UP_AXES

    parser.add_argument("paths", nargs="+", metavar="PATH", help="run directories, hl-segment folders or meshes")
    parser.add_argument("--probabilities", action="append", default=[], metavar="FILE",
                        help="per-vertex probabilities (.npy) for a mesh PATH; repeat it for several meshes, "
                             "in the order of the mesh PATHs")
    parser.add_argument("--port", type=int, default=None,
                        help="serve on this port (default: the first free one from 8080)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to listen on (default 127.0.0.1: this machine only; 0.0.0.0 shares it "
                             "with your network, on purpose)")
    parser.add_argument("--no-browser", action="store_true", help="do not open a browser tab")
    parser.add_argument("--export-dir", default=".", metavar="DIR",
                        help="where the export buttons write (default: the current folder)")
    parser.add_argument("--up", default=None, choices=UP_AXES,
                        help="up axis of meshes that do not record one (default y; runs use their own)")


def load_items(paths, probabilities=(), up=None) -> list:
    """The :class:`~hl.viewer.items.Item` of every PATH, ``--probabilities`` paired with the mesh PATHs in order."""
    from ..errors import InputError
    from .items import load_item

    meshes = [p for p in paths if not Path(p).is_dir()]
    probabilities = list(probabilities)
    if probabilities and len(probabilities) != len(meshes):
        raise InputError(f"{len(probabilities)} --probabilities file(s) for {len(meshes)} mesh PATH(s); give one "
                         f"per mesh, in the same order")
    pairs = dict(zip(meshes, probabilities))
    return [load_item(p, pairs.get(p), up) for p in paths]


def run(args) -> int:
    import sys
    import threading
    import time

    from ..atomic import check_writable_dir
    from .app import Viewer

    check_writable_dir(args.export_dir)
    items = load_items(args.paths, args.probabilities, args.up)
    viewer = Viewer(items, host=args.host, port=args.port, export_dir=args.export_dir)
    running = sum(1 for i in items if i.running)
    print(f"hl view: {viewer.url}  ({len(items)} item{'s' if len(items) != 1 else ''}"
          f"{f', {running} running (live)' if running else ''}; Ctrl-C to stop)", file=sys.stderr, flush=True)
    if not args.no_browser:
        import webbrowser

        threading.Thread(target=webbrowser.open, args=(viewer.url,), daemon=True).start()
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        print("hl view: stopped", file=sys.stderr)
    finally:
        viewer.stop()
    return 0
