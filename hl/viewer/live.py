"""Live view of runs in progress: poll their files, read them again when they change.

``hl highlight`` writes ``checkpoint.safetensors`` every ``--checkpoint-every`` iterations (field
weights, loss history, snapshots) and its final outputs at the end, each by an atomic rename. A
:class:`Watcher` thread looks at the modification times and sizes of those files every
``interval`` seconds and hands a freshly read :class:`~hl.viewer.items.Item` to a callback when they
changed. A file caught mid-replacement is simply read again at the next poll.
"""

from __future__ import annotations

import logging
import threading
from typing import Callable

from ..errors import InputError
from .items import Item, load_item, watched_stamp

log = logging.getLogger("hl")


class Watcher:
    """Poll run items and report new versions of them.

    Parameters
    ----------
    items : callable () -> list of Item
        The items on screen now (read at every poll, so items added later are watched too).
    on_change : callable (index, Item)
        Called from the watcher's thread with the item's index and its new version.
    interval : float
        Seconds between polls.
    """

    def __init__(self, items: Callable[[], list], on_change: Callable[[int, Item], None], interval: float = 1.0):
        self.items, self.on_change, self.interval = items, on_change, interval
        self._stamps = {str(item.path): watched_stamp(item) for item in items()}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="hl-view-watcher", daemon=True)

    def start(self) -> "Watcher":
        """Poll every ``interval`` seconds in a background thread until :meth:`stop`."""
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)

    def poll(self) -> int:
        """Check every run once; return how many were read again."""
        changed = 0
        for index, item in enumerate(list(self.items())):
            stamp = watched_stamp(item)
            key = str(item.path)
            if key not in self._stamps:
                self._stamps[key] = stamp
                continue
            if not stamp or stamp == self._stamps[key]:
                continue
            try:
                fresh = load_item(item.path)
            except InputError as exc:  # caught between two writes; the next poll tries again
                log.debug("%s: not readable yet (%s)", item.path, exc)
                continue
            self._stamps[key] = stamp
            fresh.name = item.name
            self.on_change(index, fresh)
            changed += 1
        return changed

    def _loop(self) -> None:
        while not self._stop.wait(self.interval):
            try:
                self.poll()
            except Exception:  # a bug here must not kill the viewer; say so and keep polling
                log.exception("live reload failed")
