"""``hl blender-addon``: write the Blender add-on as an installable zip.

Imports nothing heavy at module level: ``hl --help`` builds this parser.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import zipfile
from pathlib import Path

DESCRIPTION = """\
Write hl's Blender add-on (Blender 3.4 to 4.x) as a zip to install with Edit > Preferences > Add-ons >
Install (or, on 4.2+, Get Extensions > Install from Disk). The add-on calls this installation's hl,
hl-segment and hl refine as subprocesses; the zip records the absolute path of the hl that wrote it as
the default executable (changeable in the add-on's preferences).

example:
  hl blender-addon -o hl_blender.zip"""

#: Folder (and module) name of the add-on inside the zip.
ADDON_NAME = "hl_blender"
#: The add-on's files, relative to hl/blender/addon/.
ADDON_FILES = ("__init__.py", "blender_manifest.toml", "jobs.py", "meshio.py", "npy.py", "operators.py",
               "panel.py", "prefs.py", "results.py")


def add_arguments(parser) -> None:
    parser.add_argument("-o", "--output", metavar="ZIP", default="hl_blender.zip",
                        help="the zip to write (default hl_blender.zip)")
    parser.add_argument("--hl", metavar="PATH", default=None,
                        help="the hl executable the add-on runs (default: the one running now)")


def running_hl() -> Path | None:
    """Absolute path of the ``hl`` executable running this command, else the one beside this Python."""
    argv0 = Path(sys.argv[0]) if sys.argv and sys.argv[0] else None
    if argv0 is not None and argv0.name.lower() in ("hl", "hl.exe") and argv0.is_file():
        return Path(os.path.abspath(argv0))
    scripts = Path(sys.executable).parent
    for name in ("hl", "hl.exe"):
        if (scripts / name).is_file():
            return Path(os.path.abspath(scripts / name))
    found = shutil.which("hl")
    return Path(found).absolute() if found else None


def addon_source() -> Path:
    """The folder that holds the add-on's sources (package data of hl)."""
    return Path(__file__).with_name("addon")


def addon_zip(hl_path: str | os.PathLike) -> bytes:
    """The bytes of the add-on zip: ``hl_blender/`` with the sources and ``defaults.json``.

    Parameters
    ----------
    hl_path : path
        Recorded in ``defaults.json`` as the add-on's default ``hl``.
    """
    import io

    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as z:
        for name in ADDON_FILES:
            z.write(addon_source() / name, f"{ADDON_NAME}/{name}")
        z.writestr(f"{ADDON_NAME}/defaults.json", json.dumps({"hl": str(hl_path)}, indent=2) + "\n")
    return buffer.getvalue()


def run(args) -> int:
    from ..atomic import check_output_dir, make_dirs, write_bytes_atomic
    from ..errors import InputError

    out = Path(args.output)
    if out.suffix.lower() != ".zip":
        raise InputError(f"{out}: the add-on is a .zip file; give a name ending in .zip")
    if out.is_dir():
        raise InputError(f"{out}: is a directory, expected a .zip file name")
    if args.hl is not None:
        hl = Path(os.path.abspath(os.path.expanduser(args.hl)))
        if not hl.is_file():
            raise InputError(f"--hl {args.hl}: no such file")
    else:
        hl = running_hl()
        if hl is None:
            raise InputError("cannot tell where the hl executable is; give it with --hl PATH")
    check_output_dir(out.parent)
    make_dirs(out.parent)
    write_bytes_atomic(out, addon_zip(hl))
    print(f"wrote {out}: install it in Blender with Edit > Preferences > Add-ons > Install; it runs {hl}")
    return 0
