"""The output folder of a run (``--out``): ours to write, one run at a time, never a user's
files destroyed.

A folder a run writes into holds a marker (``MARKER``) naming it a nao_mjx run folder and a
lock file held with an exclusive ``flock`` for as long as the run lives, so a second run on the
same folder stops at once. A non-empty folder without the marker is refused. ``--overwrite``
removes only the files a run writes (``RUN_FILES``, the checkpoints, unfinished writes), before
the new run's first checkpoint, so an interrupted overwrite never leaves a mixed folder.
Nothing of ours is written through a symbolic link (a link where one of our files would be is
refused, the marker and lock are opened with ``O_NOFOLLOW``), and a run folder never lies
inside another run's folder (whose ``--overwrite`` would delete it).
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

MARKER = ".nao_mjx_run"
LOCK = ".nao_mjx.lock"
CHECKPOINTS = "checkpoints"
# Every file a finished run writes (results.write_results).
RUN_FILES = ("result.json", "history.csv", "fitness.png", "best_pose.png", "config.toml",
             "naoqi_pose.json", "best_pose.mp4", "best_pose.gif")
_TEMP_PREFIX = ".writing-"  # results.write_results' temporary folder


class RunDirError(Exception):
    """--out cannot be used (a user mistake: one line, exit status 2)."""


class RunDir:
    """A claimed run folder (locked until ``release`` or the process ends)."""

    def __init__(self, path: Path, lock_fd: int, created: bool):
        self.path, self._fd, self.created = path, lock_fd, created

    @property
    def checkpoints(self) -> Path:
        return self.path / CHECKPOINTS

    def clear(self) -> None:
        """Remove what a previous run wrote here (and only that)."""
        for name in RUN_FILES:
            (self.path / name).unlink(missing_ok=True)
        shutil.rmtree(self.checkpoints, ignore_errors=True)
        for p in self.path.glob(_TEMP_PREFIX + "*"):
            shutil.rmtree(p, ignore_errors=True)

    def release(self, remove_if_unused: bool = False) -> None:
        """Unlock; with ``remove_if_unused``, take away the marker and lock (and the folder if
        this run created it) when nothing else was written."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        if remove_if_unused:
            ours = {MARKER, LOCK}
            if {p.name for p in self.path.iterdir()} <= ours:
                for name in ours:
                    (self.path / name).unlink(missing_ok=True)
                if self.created:
                    try:
                        self.path.rmdir()
                    except OSError:
                        pass


def has_checkpoint(checkpoints: Path) -> bool:
    """A finished checkpoint is there (orbax names them by generation: a numeric folder; an
    unfinished save is a temporary folder and does not count)."""
    return checkpoints.is_dir() and any(p.is_dir() and p.name.isdigit()
                                         for p in checkpoints.iterdir())


def inspect(path: Path, *, resume: bool, overwrite: bool) -> None:
    """Check ``path`` may be used, writing nothing (RunDirError otherwise)."""
    if resume and overwrite:
        raise RunDirError("--resume and --overwrite exclude each other")
    try:
        _inspect(Path(path), resume=resume, overwrite=overwrite)
    except (OSError, RuntimeError) as err:  # a name too long, a symlink loop, no access
        why = err.strerror if isinstance(err, OSError) and err.strerror else str(err)
        raise RunDirError(f"cannot use --out {_short(path)}: {why}") from None


def _short(path) -> str:
    text = repr(str(path))
    return text if len(text) <= 120 else text[:80] + "..." + text[-30:]


def _inspect(path: Path, *, resume: bool, overwrite: bool) -> None:
    if path.exists() and not path.is_dir():
        raise RunDirError(f"--out {_short(path)} is a file, not a folder")
    resolved = path.resolve()
    for parent in resolved.parents:
        if (parent / MARKER).is_file() or (parent / MARKER).is_symlink():
            raise RunDirError(f"--out {_short(path)} lies inside the nao_mjx run folder "
                              f"{str(parent)!r} (its --overwrite would delete it): choose a "
                              "folder outside it")
    entries = {p.name for p in path.iterdir()} if path.is_dir() else set()
    for name in sorted(entries & ({MARKER, LOCK, CHECKPOINTS} | set(RUN_FILES))):
        if (path / name).is_symlink():
            raise RunDirError(f"--out {_short(path)}: {name} is a symbolic link; a run never "
                              "writes through one (remove it or choose another folder)")
        if name != CHECKPOINTS and not (path / name).is_file():
            raise RunDirError(f"--out {_short(path)}: {name} is not a file, so not a run's: "
                              "remove it or choose another folder")
    ours = MARKER in entries
    if entries - {MARKER, LOCK} and not ours:
        raise RunDirError(f"--out {_short(path)} is not empty and holds no nao_mjx run: choose "
                          "an empty or new folder")
    saved = has_checkpoint(path / CHECKPOINTS)
    has_run = saved or bool(entries & set(RUN_FILES))
    if resume and not saved:
        if "result.json" in entries:  # e.g. a run that ended at step 0: no search state
            raise RunDirError(f"--resume: the run in {str(path)!r} finished (its result.json "
                              "is there) and left no checkpoint: nothing to resume; "
                              "--overwrite starts it afresh")
        raise RunDirError(f"--resume: no checkpoint in {str(path)!r}")
    if not resume and not overwrite and has_run:
        raise RunDirError(f"{str(path)!r} holds a run: pass --resume to continue it, "
                          "--overwrite to start afresh, or another --out")


def claim(path: Path, *, resume: bool, overwrite: bool) -> RunDir:
    """Check, create and lock ``path`` for this run, and mark it ours; with ``overwrite``,
    clear the previous run's files. Raises RunDirError (nothing changed) when it cannot."""
    import fcntl

    path = Path(path)
    inspect(path, resume=resume, overwrite=overwrite)
    created = not path.exists()
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd = os.open(path / LOCK, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
    except OSError as err:
        raise RunDirError(f"cannot write to --out {str(path)!r}: {err.strerror or err}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise RunDirError(f"another nao_mjx run is using --out {str(path)!r}") from None
    run = RunDir(path, fd, created)
    try:
        marker = os.open(path / MARKER, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW,
                         0o644)
        with os.fdopen(marker, "w") as f:
            f.write(json.dumps({"tool": "nao_mjx", "note": "a nao_mjx run folder; "
                                "--overwrite removes only its files"}) + "\n")
    except OSError as err:
        run.release(remove_if_unused=True)
        raise RunDirError(f"cannot write to --out {str(path)!r}: {err.strerror or err}") from None
    if overwrite:
        run.clear()
    for p in path.glob(_TEMP_PREFIX + "*"):  # results a killed run left half-written
        shutil.rmtree(p, ignore_errors=True)
    return run
