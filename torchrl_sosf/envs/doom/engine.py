"""The ViZDoom engine process of one :class:`~torchrl_sosf.envs.doom.DoomEnv`: kept on a leash.

``DoomGame.init()`` starts the engine binary as a child process. Left alone, that
process outlives a killed parent (it ignores ``SIGTERM``) and writes ``_vizdoom.ini``
and ``_vizdoom/`` into the working directory. :class:`EngineLeash` points ViZDoom at a
tiny launcher script instead of the binary; the launcher

* puts the engine in its own process group (``setpgid(0, 0)``), so that it can be
  ended as a whole with ``killpg``;
* asks the kernel to ``SIGKILL`` it when its parent dies (``prctl(PR_SET_PDEATHSIG)``,
  kept across ``execv``), then checks that the parent is still the one that started
  it (the parent may have died in between);
* writes its pid to the scratch directory and ``chdir``s there, so that the engine's
  config and scratch files land in it, never in the working directory;
* ``execv``s the real binary with ViZDoom's arguments.

The scratch directory is ``<cache>/run/<pid>-XXXX`` and is removed, with the engine
killed, on :meth:`EngineLeash.close`, on garbage collection and at interpreter exit;
directories left by killed processes are removed by the next leash.
"""

from __future__ import annotations

import os
import shlex
import shutil
import signal
import sys
import tempfile
import time
import weakref
from pathlib import Path

__all__ = ["EngineLeash"]

# /bin/sh, then python -S -c: no shebang length or space limits on the interpreter's path
_SHELL = """#!/bin/sh
# torchrl_sosf: start the ViZDoom engine in its own process group, killed with its parent.
exec {python} -S -c {code} "$@"
"""
_LAUNCHER = """
import ctypes, os, signal, sys
os.setpgid(0, 0)
try:
    ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
except Exception:
    pass
if os.getppid() != {parent}:
    sys.exit(1)
with open({pidfile!r} + ".tmp", "w") as f:
    f.write(str(os.getpid()))
os.replace({pidfile!r} + ".tmp", {pidfile!r})
os.chdir({scratch!r})
os.execv({engine!r}, [{engine!r}] + sys.argv[1:])
"""


def _state(pid: int) -> str | None:
    """The ``/proc`` state letter of ``pid`` (``None``: no such process or no procfs)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return None


def _alive(pid: int) -> bool:
    if not os.path.isdir("/proc"):  # no procfs (macOS): zombies count as alive
        try:
            os.kill(pid, 0)
        except (ProcessLookupError, PermissionError):
            return False
        return True
    return _state(pid) not in ("Z", None)


def _kill_group(pgid: int | None) -> None:
    if pgid is None or pgid <= 1:
        return
    try:
        os.killpg(pgid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def _release(scratch: str) -> None:
    """Kill the engine started from ``scratch`` (if any) and remove the directory."""
    pid = _read_pid(scratch)
    if pid is not None and _alive(pid):
        _kill_group(pid)
    shutil.rmtree(scratch, ignore_errors=True)


def _read_pid(scratch: str) -> int | None:
    try:
        return int(Path(scratch, "pid").read_text())
    except (OSError, ValueError):
        return None


class EngineLeash:
    """Launcher and scratch directory for one ViZDoom engine process.

    ``engine`` is the real binary (default: the one of the installed ``vizdoom``);
    ``root`` the folder of the scratch directories (default
    ``default_cache_dir() / "run"``). Pass :attr:`launcher` to
    ``DoomGame.set_vizdoom_path`` before ``init()``.

    Examples:
        >>> import tempfile
        >>> leash = EngineLeash(root=tempfile.mkdtemp())
        >>> os.access(leash.launcher, os.X_OK), leash.pid  # no engine started yet
        (True, None)
        >>> leash.close()
        >>> os.path.exists(leash.scratch)
        False
    """

    def __init__(self, engine: str | None = None, root: str | os.PathLike | None = None):
        if engine is None:
            import vizdoom

            engine = os.path.join(os.path.dirname(vizdoom.__file__), "vizdoom")
        if root is None:
            from torchrl_sosf.envs.doom.scenario import default_cache_dir

            root = default_cache_dir() / "run"
        root = Path(root).expanduser()
        root.mkdir(parents=True, exist_ok=True)
        _prune(root)
        self.engine = str(engine)
        self.scratch = tempfile.mkdtemp(prefix=f"{os.getpid()}-", dir=root)
        self.launcher = os.path.join(self.scratch, "vizdoom")
        with open(self.launcher, "w") as f:
            code = _LAUNCHER.format(
                parent=os.getpid(),
                pidfile=os.path.join(self.scratch, "pid"),
                scratch=self.scratch,
                engine=self.engine,
            )
            f.write(_SHELL.format(python=shlex.quote(sys.executable), code=shlex.quote(code)))
        os.chmod(self.launcher, 0o700)
        self.config_path = os.path.join(self.scratch, "_vizdoom.ini")
        self._finalizer = weakref.finalize(self, _release, self.scratch)

    @property
    def pid(self) -> int | None:
        """Pid (= process group id) of the running engine, ``None`` before or after it."""
        pid = _read_pid(self.scratch)
        return pid if pid is not None and _alive(pid) else None

    def kill(self) -> None:
        """``SIGKILL`` the engine's process group (the scratch directory stays)."""
        pid = self.pid
        if pid is not None:
            _kill_group(pid)

    def close(self) -> None:
        """Kill the engine if it still runs and remove the scratch directory."""
        self._finalizer()

    def abandon(self) -> None:
        """Freeze (``SIGSTOP``) the engine of a hung call and let it be.

        Killing an engine while ``DoomGame.init()`` waits on it crashes the Python
        process (ViZDoom 1.3 segfaults), so a hung engine is stopped instead and
        left to the kernel: ``PDEATHSIG`` kills it when this process ends. Its
        scratch directory is removed by the next leash after that.
        """
        pid = self.pid
        if pid is not None:
            try:
                os.killpg(pid, signal.SIGSTOP)
            except (ProcessLookupError, PermissionError):
                pass
            for _ in range(100):  # the signal is delivered asynchronously: wait for the stop
                if _state(pid) in ("T", None):
                    break
                time.sleep(0.01)
        self._finalizer.detach()


def _prune(root: Path) -> None:
    """Remove the scratch directories of processes that no longer run."""
    for entry in root.iterdir():
        owner = entry.name.split("-", 1)[0]
        if entry.is_dir() and owner.isdigit() and not _alive(int(owner)):
            # only the files: its engine died with it (PDEATHSIG), and the pid may be reused
            shutil.rmtree(entry, ignore_errors=True)
