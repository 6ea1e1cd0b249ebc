"""Output folders and files of the ``splitcbf`` commands: atomic writes, one run per folder.

Every file is written under a temporary name in its folder and renamed when complete
(:func:`atomic_path`, :func:`atomic_write_text`, ...), so a kill leaves the previous version or
none, never a partial file. :class:`RunFolder` holds an output folder for one command:

- it creates the folder and takes its lock before the work starts, so an unwritable ``--out``
  and a second writer are refused at once (one-line :class:`UsageError`; a lock left by a killed
  run is taken over);
- it refuses a folder that holds an earlier run's outputs unless ``force``, which removes those
  outputs first: the files the earlier ``run.json`` lists and the names in :data:`OUTPUTS`,
  never other files (a ``resume`` continues the earlier run instead);
- it records the run in ``run.json``: version, command, scenario and the SHA-256 of its TOML,
  start and end times, the files written, and ``complete`` (false until the run has finished).

A default folder is fresh per run (:func:`fresh_folder`: ``runs/paper_s1``, then
``runs/paper_s1-2``, ...); its name comes from :func:`safe_name`, never a path from a file.
"""

from __future__ import annotations

import argparse
import contextlib
import contextvars
import json
import os
import re
import shutil
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

from . import __version__
from .errors import UsageError

if TYPE_CHECKING:
    from typing import Self

    from .config import Scenario

__all__ = [
    "OUTPUTS",
    "RUN_FILE",
    "RunFolder",
    "add_out_args",
    "atomic_path",
    "atomic_write_json",
    "atomic_write_text",
    "default_folder",
    "fresh_folder",
    "invoked_as",
    "read_json",
    "safe_name",
]

RUN_FILE = "run.json"
LOCK_FILE = ".splitcbf.lock"
OUTPUTS = frozenset(
    {
        RUN_FILE,
        "summary.json",
        "trajectory.npz",
        "trajectories.png",
        "alpha.png",
        "barrier.png",
        "episode.gif",
        "model.zip",
        "model",
        "config.json",
        "scenario.toml",
        "progress.csv",
        "tb",
        "checkpoints",
        "evaluation.json",
        "comparison.json",
        "comparison.png",
        "learning_curve.png",
        "sweep.json",
        "episodes.jsonl",
    }
)
"""Every name a command writes into its folder (what ``--force`` removes of an older run)."""

_TEMPORARY = re.compile(r"^\..*\.tmp-\d+")  # what atomic_path leaves when killed
_COMMAND: contextvars.ContextVar[list[str] | None] = contextvars.ContextVar(
    "splitcbf_command", default=None
)


def _temporary(path: Path) -> Path:
    """The temporary name of ``path``: hidden, same folder, same suffix (formats go by it)."""
    return path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink(missing_ok=True)


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a temporary path to write ``path`` through; rename it to ``path`` when done.

    The temporary file (or folder) sits beside ``path`` with the same suffix; an exception
    removes it and leaves ``path`` as it was. A folder replaces the old one (removed first).
    """
    path = Path(path)
    tmp = _temporary(path)
    _remove(tmp)
    try:
        yield tmp
        if tmp.is_dir():
            _remove(path)
        else:
            _fsync(tmp)
        os.replace(tmp, path)
    except BaseException:
        if tmp.exists():
            _remove(tmp)
        raise


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary file, fsync, rename)."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON (and a final newline) to ``path`` atomically."""
    atomic_write_text(path, json.dumps(obj, indent=2) + "\n")


def read_json(path: Path) -> Any:
    """The JSON content of ``path``; a cut-short or corrupt file is a one-line error naming it."""
    try:
        return json.loads(Path(path).read_text("utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UsageError(f"{path} is not valid JSON (cut short by a kill?): {exc}") from None


def safe_name(name: str) -> str:
    """A folder name from a scenario's name: letters, digits, ``.``, ``_``, ``-`` only.

    Anything else becomes ``_`` and leading or trailing ``.``, ``_``, ``-`` go, so a name such
    as ``/etc/x`` or ``../../x`` stays one folder below ``runs/``; nothing left gives ``run``.
    """
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._-")[:100] or "run"


def default_folder(command: str, name: str) -> Path:
    """``runs/<name>`` for ``simulate``, else ``runs/<command>/<name>`` (a :func:`safe_name`)."""
    runs = Path("runs")
    return runs / safe_name(name) if command == "simulate" else runs / command / safe_name(name)


def _cannot_write(path: Path, exc: OSError) -> UsageError:
    reason = exc.strerror or str(exc)
    return UsageError(f"--out {path}: cannot write there ({reason})")


def fresh_folder(base: Path) -> Path:
    """Create and return the first of ``base``, ``base-2``, ``base-3``, ... that did not exist."""
    for n in range(1, 10_000):
        path = base if n == 1 else base.with_name(f"{base.name}-{n}")
        try:
            path.mkdir(parents=True)
        except FileExistsError:
            continue
        except OSError as exc:
            raise _cannot_write(path, exc) from None
        return path
    raise UsageError(f"--out: {base}-2 ... {base}-9999 all exist; give --out")


def add_out_args(parser: argparse.ArgumentParser, default: str) -> None:
    """``--out DIR`` (default: a fresh ``default`` folder) and ``--force``."""
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help=f"output folder (default {default}, or {default}-2, -3, ... if that exists)",
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="replace an earlier run's outputs in OUT (other files in it are kept)",
    )


@contextlib.contextmanager
def invoked_as(argv: Sequence[str]) -> Iterator[None]:
    """Record ``argv`` as the command line in the ``run.json`` of the runs it starts."""
    token = _COMMAND.set(list(argv))
    try:
        yield
    finally:
        _COMMAND.reset(token)


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


class RunFolder:
    """An output folder held by one run (see the module docstring).

    ``with RunFolder(out, default=base, scenario=sc) as run:`` creates ``out`` (``out`` None:
    a :func:`fresh_folder` from ``base``), locks it, checks that it holds no earlier run
    (``force`` removes it; ``resume`` keeps it) and writes ``run.json`` with ``complete`` false;
    leaving the block without an error rewrites it with ``complete`` true and the outputs
    present. A run that fails before writing anything leaves no trace (a folder it created is
    removed again); ``run.path`` is the folder.
    """

    def __init__(
        self,
        out: Path | None,
        *,
        default: Path | None = None,
        scenario: Scenario | None = None,
        force: bool = False,
        resume: bool = False,
    ) -> None:
        """Hold ``out`` or a fresh folder from ``default`` (nothing happens before ``with``)."""
        if out is None and (default is None or resume):
            raise UsageError("--out is required" + (" with --resume" if resume else ""))
        self._out, self._default = out, default
        self.path = Path(out) if out is not None else Path(str(default))
        self.scenario, self.force, self.resume = scenario, force, resume
        self.files: set[str] = set()
        self._fd: int | None = None
        self._created = False
        self._record: dict[str, Any] = {}

    @classmethod
    def of_command(
        cls, args: argparse.Namespace, command: str, scenario: Scenario | None, name: str = ""
    ) -> RunFolder:
        """The folder of a parsed command: ``--out``, else a fresh one under
        :func:`default_folder` named ``name`` (default the scenario's), with the command's
        ``--force`` and ``--resume``."""
        label = name or (scenario.name if scenario is not None else command)
        return cls(
            args.out,
            default=default_folder(command, label),
            scenario=scenario,
            force=args.force,
            resume=getattr(args, "resume", False),
        )

    def __enter__(self) -> Self:
        """Create and lock the folder, apply the folder policy, write ``run.json``."""
        if self._out is None:
            self.path = fresh_folder(Path(str(self._default)))
            self._created = True
        elif self.path.exists() and not self.path.is_dir():
            raise UsageError(f"--out {self.path}: is a file, not a folder")
        else:
            self._created = not self.path.exists()
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            self._lock()
        except OSError as exc:
            raise _cannot_write(self.path, exc) from None
        try:
            self._check_earlier()
            self._record = {
                "version": __version__,
                "command": _COMMAND.get() or [Path(sys.argv[0]).name, *sys.argv[1:]],
                "cwd": os.getcwd(),
                **self._scenario_record(),
                "started": _now(),
                "finished": None,
                "complete": False,
                "files": sorted(self.files),
            }
            self._write_record()
        except BaseException:
            self._unlock()
            raise
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        """Mark the run complete (no error) or not, or remove what a run that wrote nothing left."""
        try:
            self.files.update(p.name for p in self.path.iterdir() if p.name in OUTPUTS)
            if kind is None:
                self._record.update(finished=_now(), complete=True)
                self._write_record()
            elif self.files - {RUN_FILE} or self.resume:
                with contextlib.suppress(OSError):  # keep the run's own error
                    self._write_record()  # incomplete, with the files it wrote
            else:
                (self.path / RUN_FILE).unlink(missing_ok=True)
        finally:
            self._unlock()
        if kind is not None and self._created and not any(self.path.iterdir()):
            self.path.rmdir()

    def file(self, name: str) -> Path:
        """The path of output ``name`` in the folder, recorded in ``run.json``."""
        self.files.add(name)
        return self.path / name

    def write_json(self, name: str, obj: Any) -> Path:
        """Write ``obj`` as JSON into output ``name`` atomically."""
        path = self.file(name)
        atomic_write_json(path, obj)
        return path

    @contextlib.contextmanager
    def staged(self) -> Iterator[Path]:
        """A temporary folder to write outputs into; each moves into the folder when done."""
        staging = self.path / f".staging.tmp-{os.getpid()}"
        _remove(staging)
        staging.mkdir()
        try:
            yield staging
            for item in sorted(staging.iterdir()):
                _fsync(item)
                os.replace(item, self.file(item.name))
        finally:
            _remove(staging)

    def _scenario_record(self) -> dict[str, Any]:
        if self.scenario is None:
            return {"scenario": None, "scenario_sha256": None}
        import hashlib

        from .config import scenario_to_toml

        toml = scenario_to_toml(self.scenario).encode("utf-8")
        return {"scenario": self.scenario.name, "scenario_sha256": hashlib.sha256(toml).hexdigest()}

    def _write_record(self) -> None:
        self.files.add(RUN_FILE)
        self._record["files"] = sorted(self.files)
        atomic_write_json(self.path / RUN_FILE, self._record)

    def _earlier_outputs(self) -> list[str]:
        """Names in the folder that an earlier run wrote (its ``run.json``, :data:`OUTPUTS`)."""
        listed: set[str] = set()
        record = self.path / RUN_FILE
        if record.is_file():
            try:
                files = json.loads(record.read_text("utf-8")).get("files", [])
            except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
                files = []
            listed = {f for f in files if isinstance(f, str) and Path(f).name == f != ".."}
        names = {p.name for p in self.path.iterdir()}
        return sorted(n for n in names if n in OUTPUTS or n in listed or _TEMPORARY.match(n))

    def _check_earlier(self) -> None:
        earlier = self._earlier_outputs()
        if self.resume:
            self.files.update(n for n in earlier if not _TEMPORARY.match(n))
            return
        if earlier and not self.force:
            shown = ", ".join(earlier[:4]) + (", ..." if len(earlier) > 4 else "")
            raise UsageError(
                f"--out {self.path} holds an earlier run ({shown}); pass --force to replace it "
                "or choose another folder"
            )
        for name in earlier:
            _remove(self.path / name)

    def _lock(self) -> None:
        """Take the folder's lock (``flock``: a killed holder releases it) or refuse."""
        import fcntl

        path = self.path / LOCK_FILE
        while True:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.read(fd, 32).decode("ascii", "replace").strip() or "unknown"
                os.close(fd)
                raise UsageError(
                    f"--out {self.path}: another run (pid {holder}) is writing into it; "
                    "wait for it to finish or choose another folder"
                ) from None
            try:
                same = os.stat(path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False  # its holder removed it between our open and lock: try again
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode("ascii"))
        self._fd = fd

    def _unlock(self) -> None:
        if self._fd is not None:
            (self.path / LOCK_FILE).unlink(missing_ok=True)
            os.close(self._fd)
            self._fd = None
