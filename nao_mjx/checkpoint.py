"""GA checkpoints with orbax-checkpoint: the whole ``GAState`` plus the run's identity.

Each checkpoint holds the state (population, fitness, best, generation, key, strategy data)
as host numpy arrays, so one written on a GPU restores on a CPU, a JSON ``meta`` item (object,
heights, seed, resolved config), the search loop's record (``loop``: its checks and the
history) and a SHA-256 ``digest``
of every state array and of the record. ``check_meta`` (before any long work) and ``restore``
refuse a checkpoint whose meta differs from the run asking for it or whose arrays or record
no longer match their digest (one flipped byte), and turn unreadable ones into a
``CheckpointError``: never a silent fresh start, never a resumed run on damaged numbers.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path

import jax
import numpy as np

from nao_mjx import sharding
from nao_mjx.ga import GAState


class CheckpointError(RuntimeError):
    """No usable checkpoint: damaged, or written by a different run."""


@contextlib.contextmanager
def _held_stderr(owner, leaving: bool | None = None):
    """orbax's threads print tracebacks of a failed read ("Event loop is closed") to stderr,
    during the read and after it: stderr is held in a file while it reads and replayed when
    the read worked. After a failed one, where ``owner.leaving_on_error`` (the CLI, which
    ends the process), it stays sent nowhere and the terminal's stderr is ``owner.error_fd``
    for the one line the caller says; else it is given back. ``leaving``: overrides
    ``owner.leaving_on_error`` (a failed save always ends the run)."""
    sys.stderr.flush()
    terminal = os.dup(2)
    held = tempfile.TemporaryFile()
    os.dup2(held.fileno(), 2)
    try:
        yield
    except BaseException:
        sys.stderr.flush()
        if owner.leaving_on_error if leaving is None else leaving:
            os.dup2(os.open(os.devnull, os.O_WRONLY), 2)
            owner.error_fd = terminal
        else:  # a library caller goes on: its stderr back (a late traceback may show)
            os.dup2(terminal, 2)
            os.close(terminal)
        held.close()
        raise
    sys.stderr.flush()
    os.dup2(terminal, 2)
    os.close(terminal)
    held.seek(0)
    said = held.read()
    if said:
        os.write(2, said)
    held.close()


# What a checkpoint holds, by version (in the meta: one of another version is refused as
# another run's). 2: the history in the loop record, evosax's own CMA-ES state in the state.
FORMAT = 2


def _path_name(path) -> str:
    """A leaf's path by key names alone ("extra/es/mean"), the same whether a node reads back
    as the dataclass it was saved from (evosax's state) or as a dict (no template)."""
    names = []
    for k in path:
        for attr in ("key", "name", "idx"):
            if hasattr(k, attr):
                names.append(str(getattr(k, attr)))
                break
        else:
            names.append(str(k))
    return "/".join(names)


def digest(tree) -> str:
    """SHA-256 over every array of a state (path, dtype, shape and bytes, in path order)."""
    h = hashlib.sha256()
    leaves = [(_path_name(p), leaf) for p, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]]
    for name, leaf in sorted(leaves, key=lambda item: item[0]):
        a = np.ascontiguousarray(np.asarray(leaf))
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def record_digest(record_json) -> str:
    """SHA-256 of the loop record's JSON (normalised: keys sorted, as it reads back)."""
    text = json.dumps(json.loads(json.dumps(record_json)), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _manager(directory: Path, max_to_keep: int = 2):
    import orbax.checkpoint as ocp

    kwargs = {"create": True}
    if jax.process_count() > 1:
        # Host numpy state, the same in every process: each process is its own orbax
        # "cluster" (no cross-process barriers); only process 0 ever saves (``save``).
        # orbax leaves creating the folder to us then.
        me = jax.process_index()
        kwargs = {"create": False, "multiprocessing_options": ocp.options.MultiprocessingOptions(
            primary_host=me, active_processes={me}, barrier_sync_key_prefix=f"p{me}")}
        if me == 0:
            directory.mkdir(parents=True, exist_ok=True)
    options = ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, **kwargs)
    return ocp.CheckpointManager(directory.resolve(), options=options,
                                 item_names=("state", "meta", "loop", "digest"))


def _diff(saved: dict, wanted: dict, prefix: str = "") -> list[str]:
    out = []
    for k in sorted(set(saved) | set(wanted)):
        a, b = saved.get(k), wanted.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            out += _diff(a, b, f"{prefix}{k}.")
        elif a != b:
            out.append(f"{prefix}{k}: checkpoint {a!r}, this run {b!r}")
    return out


class Checkpointer:
    """Save / find / restore the GA state of one run folder (``DIR/checkpoints``)."""

    def __init__(self, directory: str | Path, meta: dict, leaving_on_error: bool = False):
        """``leaving_on_error``: the caller ends the process after a failed read (the CLI):
        stderr then stays sent nowhere and its one line goes to ``error_fd``."""
        self.directory = Path(directory).resolve()
        self.leaving_on_error = leaving_on_error
        # JSON-normalised, as it will read back; with the checkpoint format's version.
        self.meta = json.loads(json.dumps({**meta, "checkpoint_format": FORMAT}))
        self._mgr = None
        # Where the one line of a failed save or read goes (after one, fd 2 is sent nowhere:
        # orbax's threads go on printing tracebacks there).
        self.error_fd = 2

    @property
    def mgr(self):
        if self._mgr is None:
            self._mgr = _manager(self.directory)
        return self._mgr

    def check_meta(self) -> None:
        """Raise ``CheckpointError`` now unless the latest checkpoint is this run's and its
        state matches its digest (before minutes of work that a mismatched or damaged
        --resume would waste)."""
        import orbax.checkpoint as ocp

        with _held_stderr(self):
            step = self._latest_meta()
            self._check_digest(step, self._read(step, "state", ocp.args.StandardRestore()))
            self._read_loop(step)

    def _read(self, step: int, item: str, args):
        """One item of checkpoint ``step``; a ``CheckpointError`` (damaged) when unreadable."""
        import orbax.checkpoint as ocp

        try:
            return self.mgr.restore(step, args=ocp.args.Composite(**{item: args}))[item]
        except Exception as err:  # noqa: BLE001 - orbax raises many kinds on bad files
            raise CheckpointError(f"checkpoint {step} in {self.directory} is damaged "
                                  f"({item} unreadable: {type(err).__name__})") from None

    def _check_digest(self, step: int, state) -> None:
        if digest(state) != self._digests(step).get("sha256"):
            raise CheckpointError(f"checkpoint {step} in {self.directory} is damaged (its "
                                  "state does not match its checksum)")

    def _digests(self, step: int) -> dict:
        import orbax.checkpoint as ocp

        saved = self._read(step, "digest", ocp.args.JsonRestore())
        if not isinstance(saved, dict):
            raise CheckpointError(f"checkpoint {step} in {self.directory} is damaged (its "
                                  "checksums are unreadable)")
        return saved

    def _read_loop(self, step: int):
        """The loop record of checkpoint ``step`` (None if it holds none), checked against its
        checksum: a flipped digit in it would otherwise resume with another verified pose."""
        import orbax.checkpoint as ocp

        if not (self.directory / str(step) / "loop").exists():
            return None
        loop = self._read(step, "loop", ocp.args.JsonRestore())
        want = self._digests(step).get("loop_sha256")
        if want is None:
            raise CheckpointError(f"checkpoint {step} in {self.directory} has no checksum of "
                                  "its loop record (written by an older nao_mjx): start anew "
                                  "with --overwrite")
        if record_digest(loop) != want:
            raise CheckpointError(f"checkpoint {step} in {self.directory} is damaged (its "
                                  "loop record does not match its checksum)")
        return loop

    def _latest_meta(self) -> int:
        import orbax.checkpoint as ocp

        try:
            step = self.mgr.latest_step()
        except Exception as err:  # noqa: BLE001 - orbax raises many kinds on bad folders
            raise CheckpointError(f"cannot read checkpoints in {self.directory}: {err}") from None
        if step is None:
            raise CheckpointError(f"no checkpoint to resume in {self.directory}")
        saved = self._read(step, "meta", ocp.args.JsonRestore())
        differences = _diff(saved, self.meta)
        if differences:
            raise CheckpointError("checkpoint was written by another run: "
                                  + "; ".join(differences[:4]))
        return step

    def save(self, state: GAState, record=None) -> int:
        """Write ``state`` (and the search loop's ``record``, a ``loop.Record``: what was
        checked) under its generation number (blocking until it is on disk).

        With several processes every process calls this (the state is gathered), and only
        process 0 writes."""
        import orbax.checkpoint as ocp

        host = sharding.to_host(state)
        step = int(host.generation)
        if not sharding.is_primary():
            return step
        # orbax's writer threads print tracebacks of a failed save ("Event loop is closed")
        # from inside it and after it: held while saving, replayed after a save that worked,
        # and after a failed one sent nowhere for good (the caller says the one line through
        # ``error_fd`` and ends the process).
        digests = {"sha256": digest(host._asdict())}
        items = {"state": ocp.args.StandardSave(host._asdict()),
                 "meta": ocp.args.JsonSave(self.meta)}
        if record is not None:
            items["loop"] = ocp.args.JsonSave(record.to_json())
            digests["loop_sha256"] = record_digest(record.to_json())
        items["digest"] = ocp.args.JsonSave(digests)
        with _held_stderr(self, leaving=True):
            try:
                if self.mgr.latest_step() == step:  # on disk (a finished run's last save)
                    return step
                self.mgr.save(step, args=ocp.args.Composite(**items), force=True)
                self.mgr.wait_until_finished()
            except Exception as err:  # noqa: BLE001 - a full disk shows as many orbax errors
                self._mgr = None  # a manager that failed mid-save is not reused
                self.drop_unfinished(quiet_s=0.0)  # at once: the caller waits for quiet
                raise CheckpointError(f"cannot write checkpoint {step} in {self.directory}: "
                                      f"{_os_cause(err)}; --out stays resumable from its last "
                                      "finished checkpoint, if any") from None
        return step

    def leave_after_failed_save(self, err: Exception, status: int):
        """End the process after a failed save: orbax's writer threads may still touch it and
        its closed event loop (tracebacks, sent nowhere by ``save``) while its unfinished
        folder is removed, so the one line goes to the terminal's stderr (``error_fd``)."""
        sys.stdout.flush()
        os.write(self.error_fd, f"error: {err}\n".encode(errors="backslashreplace"))
        self.drop_unfinished()
        os._exit(status)

    def drop_unfinished(self, quiet_s: float = 0.5, limit_s: float = 5.0):
        """Remove a save orbax could not finish (its temporary folder), so that the folder
        stays resumable from the previous checkpoint. orbax's writer threads may still be
        creating parts of it after the failure (seen under load): remove until none has
        reappeared for ``quiet_s`` (at most ``limit_s``)."""
        import shutil
        import time

        deadline, quiet_since = time.monotonic() + limit_s, None
        while time.monotonic() < deadline:
            leftovers = list(self.directory.glob("*.orbax-checkpoint-tmp*"))
            for tmp in leftovers:
                shutil.rmtree(tmp, ignore_errors=True)
            now = time.monotonic()
            if leftovers:
                quiet_since = None
            elif quiet_since is None:
                quiet_since = now
            elif now - quiet_since >= quiet_s:
                return
            time.sleep(0.05)

    def restore(self, template: GAState):
        """(state, loop record JSON or None) of the latest checkpoint, checked against this
        run's meta, shapes and digest."""
        with _held_stderr(self):
            return self._restore(template)

    def _restore(self, template: GAState):
        import orbax.checkpoint as ocp

        step = self._latest_meta()
        host_template = jax.tree.map(np.asarray, template)._asdict()
        restored = self._read(step, "state", ocp.args.StandardRestore(host_template))
        restored = {k: restored.get(k, {} if k == "extra" else None) for k in GAState._fields}
        state = GAState(**jax.tree.map(np.asarray, restored))
        self._check_digest(step, state._asdict())
        got = jax.tree_util.tree_flatten_with_path(state)[0]
        want = jax.tree_util.tree_flatten_with_path(template)[0]
        if [p for p, _ in got] != [p for p, _ in want]:
            raise CheckpointError(f"checkpoint {step} in {self.directory} is damaged "
                                  "(its state has other fields than this run's)")
        for (path, a), (_, b) in zip(got, want):
            name = jax.tree_util.keystr(path)
            if np.shape(a) != np.shape(b) or np.asarray(a).dtype != np.asarray(b).dtype:
                raise CheckpointError(f"checkpoint {step} in {self.directory} is damaged "
                                      f"({name} has shape {np.shape(a)}, expected "
                                      f"{np.shape(b)})")
            checked = "extra" not in name
            if checked and np.issubdtype(np.asarray(a).dtype, np.floating) and \
                    not np.all(np.isfinite(a)):
                raise CheckpointError(f"checkpoint {step} in {self.directory} is damaged "
                                      f"({name} is not finite)")
        return jax.tree.map(jax.numpy.asarray, state), self._read_loop(step)

    def close(self):
        if self._mgr is not None:
            try:
                self._mgr.close()
            except Exception:  # noqa: BLE001 - closing after a failed save: nothing to keep
                pass
            self._mgr = None


def _os_cause(err: BaseException) -> str:
    """The OS error behind an orbax/tensorstore exception chain, in words."""
    seen = err
    while seen is not None:
        if isinstance(seen, OSError) and seen.strerror:
            return seen.strerror
        seen = seen.__cause__ or seen.__context__
    text = str(err).splitlines()[0] if str(err) else type(err).__name__
    return text[:160]


def leave_quietly(line: str, status: int, fd: int = 2):
    """Say ``line`` on ``fd`` (the terminal's stderr: ``Checkpointer.error_fd``) and end the
    process now: orbax's threads, left over from a failed read, would print tracebacks at a
    normal exit (and the run's lock goes with the process)."""
    sys.stdout.flush()
    sys.stderr.flush()
    os.write(fd, (line + "\n").encode(errors="backslashreplace"))
    os.dup2(os.open(os.devnull, os.O_WRONLY), 2)
    os._exit(status)
