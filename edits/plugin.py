"""What an editing operation is, and how ``hl-edit`` finds them.

An operation is an :class:`EditPlugin`: a name, a one-line summary, a
function that declares its command-line options, and a function that
applies it to a :class:`~hl.highlighted_mesh.HighlightedMesh` given the
parsed options. The pure operation itself (``edits.extrude.extrude`` and
friends) lives beside its plugin and knows nothing of argparse.

Plugins are found through the entry-point group ``hl.edits``; the built-ins
register exactly the way a third-party package would::

    [project.entry-points."hl.edits"]
    twist = "my_package.twist:PLUGIN"

where ``my_package.twist.PLUGIN`` is an :class:`EditPlugin`.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Callable

from hl.errors import InputError

if TYPE_CHECKING:  # keep `hl-edit --help` free of torch
    from hl.highlighted_mesh import HighlightedMesh

#: Entry-point group that holds every editing operation.
ENTRY_POINT_GROUP = "hl.edits"


@dataclass(frozen=True)
class EditPlugin:
    """One editing operation, as ``hl-edit`` sees it.

    Attributes
    ----------
    name : str
        The operation's name on the command line (must equal the entry-point name).
    summary : str
        One line, shown by ``hl-edit --list``.
    add_arguments : callable(parser) -> None
        Declares the operation's options on an argparse parser (or argument
        group). Option names must not clash with the common options of
        ``hl-edit`` (``-o``, ``--run``, ``--from``, ``--probabilities``,
        ``--object``, ``--prompt``, ``--pipeline`` and the highlighter's).
    apply : callable(HighlightedMesh, argparse.Namespace) -> HighlightedMesh
        Runs the operation with the parsed options. Raise
        :class:`~hl.errors.InputError` for bad option values.
    description : str
        Longer text for ``hl-edit NAME --help`` (defaults to the summary).
    uses_look : bool
        The operation reads the input's colours or texture (``style``,
        ``compose``): ``hl-edit`` then loads them with MESH and hands the
        steps an :class:`~edits.styled.StyledHighlightedMesh`.
    own_regions : bool
        The operation declares its own region options (``compose``: several
        ``--runs``, ``--probabilities P1 P2 ...``, ``--labels``): its step is
        parsed without the common region sources, and when it comes first
        and no common source is given, ``hl-edit`` starts from MESH with p = 0.
    """

    name: str
    summary: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    apply: Callable[["HighlightedMesh", argparse.Namespace], "HighlightedMesh"]
    description: str = ""
    uses_look: bool = False
    own_regions: bool = False


@dataclass(frozen=True)
class PluginEntry:
    """A registered operation, loaded on demand.

    ``error`` is set (and ``plugin`` None) when the entry point could not be
    loaded or does not hold an :class:`EditPlugin`.
    """

    name: str
    value: str
    plugin: EditPlugin | None
    error: str | None = None


def _check(name: str, obj) -> EditPlugin:
    if not isinstance(obj, EditPlugin):
        for attr in ("name", "summary", "add_arguments", "apply"):
            if not hasattr(obj, attr):
                raise TypeError(f"expected an edits.EditPlugin, got {type(obj).__name__}")
    if obj.name != name:
        raise TypeError(f"registered as '{name}' but calls itself '{obj.name}'")
    if not callable(obj.add_arguments) or not callable(obj.apply):
        raise TypeError("add_arguments and apply must be callable")
    return obj


def discover() -> dict[str, PluginEntry]:
    """Load every operation registered under ``hl.edits``, sorted by name.

    A plugin that fails to import is reported in its entry (``error``), not
    raised, so that one broken third-party package cannot break the others.
    """
    found: dict[str, PluginEntry] = {}
    for ep in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
        if ep.name in found:  # the same distribution seen twice on sys.path
            continue
        try:
            plugin = _check(ep.name, ep.load())
            found[ep.name] = PluginEntry(ep.name, ep.value, plugin)
        except Exception as exc:  # a third party's bug: report, keep going
            found[ep.name] = PluginEntry(ep.name, ep.value, None, f"{type(exc).__name__}: {exc}")
    return found


def get_plugin(name: str, registry: dict[str, PluginEntry] | None = None) -> EditPlugin:
    """The operation called ``name``.

    Raises
    ------
    InputError
        No such operation (with the closest names), or it failed to load.
    """
    import difflib

    registry = discover() if registry is None else registry
    entry = registry.get(name)
    if entry is None:
        close = difflib.get_close_matches(name, list(registry), n=1)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        raise InputError(f"unknown operation '{name}'{hint} (available: {', '.join(registry) or 'none'}; "
                         f"see hl-edit --list)")
    if entry.plugin is None:
        raise InputError(f"operation '{name}' ({entry.value}) failed to load: {entry.error}")
    return entry.plugin
