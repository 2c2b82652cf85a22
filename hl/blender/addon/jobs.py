"""hl commands as background processes: start one, follow its progress, stop it (no bpy here).

A :class:`Job` runs one command (``hl highlight``, ``hl-segment``, ``hl refine``,
``hl stylize``) with ``--progress lines``, its output going to a log file that
:meth:`Job.poll` reads on from where it stopped (no pipe: Blender never waits
on one, and a command outlives a Blender that quits or crashes without a broken
pipe), and turns the ``hl-progress {json}`` lines into
``done``/``total``/``similarity``. :meth:`Job.cancel` sends SIGINT to the
command's process group, which makes hl finish the current iteration, write a
checkpoint and exit with status 130.
"""

from __future__ import annotations

import collections
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time

PROGRESS_PREFIX = "hl-progress "
#: hl's one-line user errors: "hl: error: ...", "hl-segment: error: ...".
ERROR_LINE = re.compile(r"^[\w.-]+(?: [\w-]+)?: error: ")
#: Exit status of an hl command stopped by SIGINT (hl.cli_common.EXIT_INTERRUPTED).
EXIT_INTERRUPTED = 130
#: Variables of Blender's own Python that must not leak into hl's.
_DROPPED_ENV = ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP", "PYTHONNOUSERSITE")


class UserError(Exception):
    """Something the user can fix; shown as one line (a Blender report), never a traceback."""


def find_executable(path: str, what: str = "hl") -> str:
    """The absolute path of ``path`` (a file, or a name looked up on PATH), or a :class:`UserError`.

    Parameters
    ----------
    path : str
        As set in the add-on's preferences.
    what : str
        The command's name, for the message.
    """
    where = "set its path in Edit > Preferences > Add-ons > hl"
    path = os.path.expanduser((path or "").strip())
    if not path:
        raise UserError(f"{what} not found: no path set; {where}")
    if os.path.dirname(path):
        if os.path.isfile(path) and os.access(path, os.X_OK):
            return os.path.abspath(path)
        raise UserError(f"{what} not found at {path}; {where} (the path of the hl that ran `hl blender-addon`)")
    found = shutil.which(path)
    if not found:
        raise UserError(f"{what} not found on PATH; {where}")
    return found


def sibling_executable(hl_path: str, name: str) -> str:
    """``hl-segment`` (``name``) in the folder of ``hl_path``, else on PATH."""
    folder, base = os.path.split(hl_path)
    suffix = os.path.splitext(base)[1] if sys.platform == "win32" else ""
    candidate = os.path.join(folder, name + suffix)
    if os.path.isfile(candidate) and os.access(candidate, os.X_OK):
        return candidate
    return find_executable(name, name)


class Job:
    """One hl command running in the background.

    Parameters
    ----------
    argv : list of str
        The command line; it should include ``--progress lines``.
    label : str
        What it does, for the status bar ("highlight 'hat' on Camel").
    units : int
        Optimisations the command runs one after the other (hl-segment: one per
        region); the progress counts them all.
    log : path, optional
        Where the command's output (stdout and stderr) goes; default: a new temporary file.

    Attributes
    ----------
    done, total : int
        Iterations done and planned of the current optimisation (``unit`` of ``units``).
    similarity, loss, elapsed : float or None
        From the last progress line.
    output : deque of str
        The command's last 400 lines other than progress lines.
    cancels : int
        How many times :meth:`cancel` sent a signal.
    """

    def __init__(self, argv: list[str], label: str, units: int = 1, log=None):
        self.argv, self.label, self.units = [str(a) for a in argv], label, max(1, units)
        env = {k: v for k, v in os.environ.items() if k not in _DROPPED_ENV}
        env["PYTHONUNBUFFERED"] = "1"
        options = {}
        if sys.platform == "win32":
            options["creationflags"] = subprocess.CREATE_NEW_PROCESS_GROUP
        else:
            options["start_new_session"] = True  # its own process group: cancel() reaches every child
        try:
            if log is None:
                handle, log = tempfile.mkstemp(prefix="hl-", suffix=".log")
                os.close(handle)
            self.log = os.path.abspath(log)
            os.makedirs(os.path.dirname(self.log), exist_ok=True)
            with open(self.log, "wb") as sink:
                self.process = subprocess.Popen(self.argv, stdin=subprocess.DEVNULL, stdout=sink,
                                                stderr=subprocess.STDOUT, env=env, **options)
            self._reader = open(self.log, "rb")  # noqa: SIM115 (read on as the command writes; closed at its end)
        except OSError as exc:
            raise UserError(f"cannot start {self.argv[0]}: {exc.strerror or exc}") from None
        self._pending = b""
        self.output: collections.deque = collections.deque(maxlen=400)
        self.done = self.total = self.unit = 0
        self.similarity = self.loss = self.elapsed = None
        self.cancels = 0
        self.started = time.monotonic()
        self._seen_progress = False
        self._finished = False

    def poll(self) -> bool:
        """Take in the output so far; True once the command exited and all its output is read."""
        if self._finished:
            return True
        exited = self.process.poll() is not None  # before reading, so that nothing written after is missed
        self._pending += self._reader.read()
        *lines, self._pending = self._pending.split(b"\n")
        if exited:
            lines.append(self._pending)
            self._pending = b""
            self._reader.close()
            self._finished = True
        for line in lines:
            text = line.decode("utf-8", errors="replace").rstrip("\r")
            if text:
                self._take(text)
        return self._finished

    def _take(self, line: str) -> None:
        if line.startswith(PROGRESS_PREFIX):
            try:
                record = json.loads(line[len(PROGRESS_PREFIX):])
                done, total = int(record["done"]), int(record["total"])
            except (ValueError, KeyError, TypeError):
                return
            if self._seen_progress and done < self.done:  # the next optimisation began (hl-segment)
                self.unit = min(self.unit + 1, self.units - 1)
            self._seen_progress = True
            self.done, self.total = done, total
            self.loss, self.similarity = record.get("loss"), record.get("similarity")
            self.elapsed = record.get("elapsed")
            return
        self.output.append(line)
        print(line, flush=True)  # hl's warnings and summary, in Blender's console

    @property
    def fraction(self) -> float:
        """Share of all the command's iterations done, in [0, 1]."""
        if not self.total:
            return 0.0
        return min(1.0, (self.unit * self.total + self.done) / (self.units * self.total))

    def status(self) -> str:
        """One line for Blender's status bar."""
        parts = [f"hl: {self.label}"]
        if self.total:
            unit = f" (part {self.unit + 1} of {self.units})" if self.units > 1 else ""
            parts.append(f"iteration {self.done}/{self.total}{unit}, {self.fraction:.0%}")
        if self.similarity is not None:
            parts.append(f"CLIP similarity {self.similarity:.3f}")
        seconds = int(time.monotonic() - self.started)
        parts.append(f"{seconds // 60}:{seconds % 60:02d}")
        parts.append("stopping after this iteration..." if self.cancels else "Esc to stop")
        return " \u2014 ".join(parts)

    def cancel(self) -> None:
        """Ask the command to stop: SIGINT to its process group (a second call sends it again)."""
        if self.process.poll() is not None:
            return
        self.cancels += 1
        try:
            if sys.platform == "win32":
                self.process.send_signal(signal.CTRL_BREAK_EVENT)
            else:
                os.killpg(os.getpgid(self.process.pid), signal.SIGINT)
        except (OSError, ProcessLookupError):
            pass

    def kill(self) -> None:
        """Stop at once (Blender is quitting)."""
        if self.process.poll() is None:
            self.process.kill()

    def wait(self, on_update=None, interval: float = 0.1) -> int:
        """Block until the command exits; call ``on_update(job)`` after each poll. Returns the exit status."""
        while not self.poll():
            if on_update is not None:
                on_update(self)
            time.sleep(interval)
        return self.returncode

    @property
    def returncode(self):
        return self.process.returncode

    @property
    def interrupted(self) -> bool:
        return self.returncode == EXIT_INTERRUPTED or (self.cancels > 0 and self.returncode not in (0, 2))

    def error_message(self) -> str:
        """hl's own one-line error, else the last thing it printed, as one line."""
        for line in reversed(self.output):
            if ERROR_LINE.match(line):
                return line.strip()
        last = next((line.strip() for line in reversed(self.output) if line.strip()), "")
        return f"{os.path.basename(self.argv[0])} failed (exit status {self.returncode})" + \
            (f": {last[:300]}" if last else "") + f"; its output is in {self.log}"
