"""Meshes that come with the install: the sample meshes inside the pymeshlab wheel.

``hl highlight --example cow`` and the notebook use them, so a first run
needs no download::

    mesh = hl.load_mesh(hl.example_mesh("cow"))
"""

from __future__ import annotations

from pathlib import Path

from .errors import InputError


def example_folder() -> Path:
    """The folder of pymeshlab's sample meshes (``pymeshlab/tests/sample_meshes``)."""
    import pymeshlab

    return Path(pymeshlab.__file__).parent / "tests" / "sample_meshes"


def example_names() -> list[str]:
    """Names :func:`example_mesh` accepts (``cow``, ``bunny``, ``airplane``, ...), sorted."""
    return sorted(p.stem for p in example_folder().glob("*.obj"))


def example_mesh(name: str, what: str | None = None) -> Path:
    """Path of the sample mesh ``name`` (an OBJ file shipped with pymeshlab).

    Parameters
    ----------
    name : str
        E.g. ``"cow"`` (2904 vertices, y up, facing +z), ``"bunny"``, ``"airplane"``.
    what : str, optional
        How the caller names the argument in the error message (default ``example_mesh('NAME')``).

    Raises
    ------
    InputError
        No sample mesh has that name (the message lists the ones there are).
    """
    path = example_folder() / f"{name}.obj"
    if not path.is_file():
        raise InputError(f"{what or f'example_mesh({name!r})'}: no such sample mesh "
                         f"(have: {', '.join(example_names())})")
    return path
