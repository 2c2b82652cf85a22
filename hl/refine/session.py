"""What a click does not change, prepared once and kept for the next click.

A refinement needs the mesh's rasteriser, anchors and view bank, the
guidance (CLIP with the prompt's text embedding) and the surface graph the
clicks spread over. None of them depends on the field or the clicks, so
successive refinements of one mesh in one process (the viewer's Refine
button, a script clicking again and again, the click benchmark) share them:
the most recent :class:`Session` is kept and reused while the mesh and the
run's settings are the same. Its view bank is lazy (each view is
rasterised when first drawn), so a short refinement rasterises only the few
views it draws, and later ones reuse them.

Only one session is kept (a CLIP model holds about a gigabyte);
:func:`clear_sessions` lets it go. A session is used by one refinement at a
time: a second one running meanwhile in another thread prepares its own.
"""

from __future__ import annotations

import copy
import hashlib
import json
import threading
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

#: Settings that a refinement sets per call; the prepared state does not depend on them.
PER_CALL = ("iterations", "lr", "snapshot_every", "checkpoint_every")

_lock = threading.Lock()
_kept: Session | None = None


@dataclass
class Session:
    """Prepared state for refining one mesh under one run configuration.

    Attributes
    ----------
    key : str
        Digest of the mesh's arrays and the configuration (without :data:`PER_CALL`).
    highlighter : Highlighter
        Mesh, rasteriser, anchors and a lazy view bank; its ``guidance`` is set per refinement.
    """

    key: str
    highlighter: object
    _surface: object = None
    _clip: object = None
    busy: threading.Lock = field(default_factory=threading.Lock)

    @property
    def surface(self):
        """The mesh's :class:`~hl.refine.surface.SurfaceGraph` (made on first use)."""
        if self._surface is None:
            from .surface import surface_graph

            self._surface = surface_graph(self.highlighter.mesh.V, self.highlighter.mesh.F)
        return self._surface

    def clip_guidance(self):
        """The run's CLIP guidance (model, prompt, precision from its config), loaded on first use."""
        if self._clip is None:
            from ..clip_model import load_clip
            from ..guidance import ClipGuidance

            config = self.highlighter.config
            clip = load_clip(config.clip, self.highlighter.device, config.precision)
            self._clip = ClipGuidance(clip, config.prompt, config.augment)
        return self._clip

    def use(self, guidance, config) -> object:
        """Set the guidance and the per-call settings; return the highlighter, its bank ready."""
        from ..views import ViewBank

        h = self.highlighter
        for name in PER_CALL:
            setattr(h.config.optim, name, getattr(config.optim, name))
        guidance.prepare(h.shader, h.F_device)
        h.guidance = guidance
        if h.bank is None:  # the run recorded its primary view; only an unrecorded one is searched for
            h.bank = ViewBank(h.rasterizer, h.anchors, h.primary_view(), h.config.views, h.config.render,
                              h.config.optim.seed, h.device, lazy=True)
        return h


def session_key(mesh, config) -> str:
    """Digest of a mesh's vertices and faces and of a configuration without the per-call settings."""
    from ..config import config_to_dict

    settings = config_to_dict(config)
    for name in PER_CALL:
        settings["optim"].pop(name, None)
    digest = hashlib.sha1(json.dumps(settings, sort_keys=True).encode())
    digest.update(np.ascontiguousarray(mesh.V, np.float64).tobytes())
    digest.update(np.ascontiguousarray(mesh.F, np.int64).tobytes())
    return digest.hexdigest()


@contextmanager
def session(mesh, config, progress="none"):
    """The kept :class:`Session` for ``mesh`` and ``config`` when there is a free one, else a new one.

    Parameters
    ----------
    mesh : Mesh
    config : HighlightConfig
        The run's configuration (its ``device`` and ``threads`` included).
    progress : bool or str
        Progress display of the highlighter.
    """
    global _kept
    from ..highlighter import Highlighter
    from .constraint import NoGuidance

    key = session_key(mesh, config)
    with _lock:
        found = _kept if _kept is not None and _kept.key == key and _kept.busy.acquire(blocking=False) else None
    if found is None:
        found = Session(key, Highlighter(mesh, copy.deepcopy(config), NoGuidance(), progress))
        found.busy.acquire()
    found.highlighter.progress = found.highlighter.progress if progress is None else _mode(progress)
    try:
        yield found
    finally:
        found.highlighter.guidance = None  # the next refinement sets its own
        found.busy.release()
        with _lock:
            _kept = found


def _mode(progress):
    from ..loop import progress_mode

    return progress_mode(progress)


def clear_sessions() -> None:
    """Let the kept session go (its CLIP model, views and graph), e.g. to free memory."""
    global _kept
    with _lock:
        _kept = None
