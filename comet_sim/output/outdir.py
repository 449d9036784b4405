"""Output directories and files of runs: claimed before anything is simulated, written atomically.

* :func:`claim_out_dir` claims a run's directory exclusively, before simulating:
  a new directory is made with one atomic ``mkdir`` (the default
  ``runs/<timestamp>`` name gets ``-2``, ``-3``, ... on a collision), and a
  lock (:data:`LOCK`, ``flock``-ed, so a killed run never leaves a stale one)
  is held inside it until the run ends. A directory in use by another running
  process is refused, ``--overwrite`` or not. Reusing a directory
  (``--overwrite``) first removes the old run's ``metrics.json`` (the file that
  declares a run's outcome), and :func:`remove_stale` removes, at the end, the
  old run's files that the new run did not rewrite.
* :func:`atomic_target` / :func:`write_text_atomic`: every file is written
  under a temporary name in its directory, fsync-ed, then renamed over the
  final name. A rename replaces a symbolic link placed there instead of
  writing through it; a directory in the way is an :class:`OutputError`.
* Problems with the path given (a file, a dangling link, an unwritable place,
  in use) are :class:`~comet_sim.base.config.ConfigError` (exit 2, nothing
  written); a failure while writing (disk full, I/O error) is an
  :class:`OutputError` (exit 74).
"""
from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import fcntl
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Iterable

from comet_sim.base.config import ConfigError

#: The lock file inside a claimed directory (removed when the run ends).
LOCK = ".comet-sim.lock"
#: Every file name comet-sim writes into a run directory (what --overwrite may remove).
KNOWN_FILES = ("metrics.json", "timeseries.csv", "report.html", "run.rrd", "run.rbl", "fuzzy.npz", "error.log",
               "frf.csv", "fit.json", "bode.png", "comparison.json", "comparison.html", "results.csv",
               "summary.html", "sweep.json")
#: Files that declare a run's outcome: removed first when a directory is reused.
MARKERS = ("metrics.json", "fit.json", "comparison.json")
#: errno values that mean "the output could not be written" (exit 74), not a bug.
IO_ERRNOS = {getattr(errno, n) for n in ("ENOSPC", "EDQUOT", "EFBIG", "EROFS", "EIO", "EACCES", "EPERM",
                                          "EISDIR", "ENOTDIR", "ELOOP", "ENAMETOOLONG", "EEXIST", "ENOENT",
                                          "EBUSY", "ETXTBSY", "EMLINK", "EXDEV") if hasattr(errno, n)}

_claimed: list[Path] = []       # directories claimed by this process, latest last
_held: set[str] = set()         # the real paths of the directories whose lock this process holds now


def _file_mode() -> int:
    """0o666 less the process umask (mkstemp makes 0o600 files; outputs get the usual mode)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


class OutputError(OSError):
    """A run's output could not be written (disk full, I/O error, a directory in the way)."""


def io_error(e: OSError, what: str | Path | None = None) -> OutputError:
    """An :class:`OutputError` with a one-line message from an OSError."""
    if isinstance(e, OutputError):
        return e
    target = what if what is not None else (e.filename or "")
    target = re.sub(r"/\.staging-[^/]+", "", str(target))      # name the file as it will be, not its staging copy
    msg = f"cannot write {target}: {e.strerror or e}" if target else f"{e.strerror or e}"
    err = OutputError(e.errno, " ".join(str(msg).split()))
    return err


def last_claimed() -> Path | None:
    """The directory this process claimed last (where the CLI puts error.log), or None."""
    return _claimed[-1] if _claimed else None


# ----------------------------------------------------------------------------- checks

def default_run_dir(root: str | Path = "runs") -> Path:
    """A new ``runs/<timestamp>`` path (not created; :func:`claim_out_dir` makes the name unique)."""
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    p = Path(root) / stamp
    i = 2
    while os.path.lexists(p):
        p = Path(root) / f"{stamp}-{i}"
        i += 1
    return p


def _can_write_in(d: Path) -> bool:
    """True if a directory can really be created in ``d`` (probed, then removed).

    ``os.access`` alone is not enough: it says yes to root for read-only
    mounts and pseudo file systems such as /proc.
    """
    if not os.access(d, os.W_OK | os.X_OK):
        return False
    try:
        probe = tempfile.mkdtemp(prefix=".comet-sim-probe-", dir=d)
    except OSError:
        return False
    os.rmdir(probe)
    return True


#: room left in a path for the names written inside a run directory (staging and temporary files)
_INNER_NAME_ROOM = 64


def check_path_length(p: str | Path, field: str = "out") -> None:
    """Refuse (ConfigError) a path the file system cannot hold: a component longer than its
    ``NAME_MAX`` (usually 255 bytes), or a whole path whose files would pass ``PATH_MAX``."""
    p = Path(p)
    base = Path(os.path.abspath(p))
    anc = base
    while anc != anc.parent:
        try:
            if os.path.lexists(anc):
                break
        except OSError:
            pass
        anc = anc.parent

    def limit(name: str, default: int) -> int:
        try:
            return int(os.pathconf(anc, name))
        except (OSError, ValueError):
            return default
    name_max, path_max = limit("PC_NAME_MAX", 255), limit("PC_PATH_MAX", 4096)
    for part in p.parts:
        n = len(os.fsencode(part))
        if n > name_max:
            raise ConfigError(field, f"a name of {n} bytes in {str(p)[:60]}...: allowed at most {name_max} "
                                     f"bytes per name on this file system")
    n = len(os.fsencode(str(base)))
    if n + _INNER_NAME_ROOM > path_max:
        raise ConfigError(field, f"the path is {n} bytes long: allowed at most {path_max - _INNER_NAME_ROOM} "
                                 f"bytes (PATH_MAX {path_max}, less room for the files inside)")


def check_links(p: Path, field: str = "out") -> None:
    """Refuse ``p`` if it is a symbolic link, or if one of its parents is a dangling one."""
    if p.is_symlink():
        if not p.exists():
            raise ConfigError(field, f"{p} is a dangling symbolic link")
        raise ConfigError(field, f"{p} is a symbolic link; give the path it points to")
    for a in p.parents:
        if a.is_symlink() and not a.exists():
            raise ConfigError(field, f"cannot create {p}: {a} is a dangling symbolic link")


def _check_names(p: Path, names: Iterable[str] = KNOWN_FILES, field: str = "out") -> None:
    """Refuse a reused directory where an output file name is taken by a directory, or by
    something that is not a regular file (a FIFO, a device, a socket), before anything in it
    is removed or written."""
    for n in names:
        q = p / n
        if q.is_symlink():
            continue                          # links are replaced, never followed
        if q.is_dir():
            raise ConfigError(field, f"{q} is a directory; the run writes a file of that name")
        if q.exists() and not q.is_file():
            raise ConfigError(field, f"{q} is not a regular file (a FIFO or a device); the run writes a "
                                     f"file of that name")


def check_out_dir(out: str | Path | None, overwrite: bool = False) -> Path:
    """Validate an output directory without creating it (see :func:`claim_out_dir` to claim it).

    Raises :class:`ConfigError` (field ``out``) if the directory exists and
    ``overwrite`` is false, if it is a file or a symbolic link, if a parent is
    a dangling link, or if it could not be created because the nearest
    existing parent is not a writable directory.
    """
    p = Path(out) if out is not None else default_run_dir()
    check_path_length(p)
    check_links(p)
    if p.exists():
        if not p.is_dir():
            raise ConfigError("out", f"{p} exists and is not a directory")
        if not overwrite and any(c.name != LOCK for c in p.iterdir()):
            raise ConfigError("out", f"{p} already exists; pass --overwrite to reuse it")
        if not _can_write_in(p):
            raise ConfigError("out", f"{p} is not writable")
        _check_names(p)
        return p
    parent = p.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not _can_write_in(parent):
        raise ConfigError("out", f"cannot create {p}: {parent} is not a writable directory")
    return p


def make_out_dir(p: Path) -> Path:
    """Create a directory checked by :func:`check_out_dir` (prefer :func:`claim_out_dir`)."""
    return ensure_dir(p)


def ensure_dir(p: str | Path) -> Path:
    """Make directory ``p`` (and parents); a symbolic link on the way, ``p`` included, is replaced
    where it lies inside a directory this process has claimed (``out/f1`` a link, for
    ``out/f1/fuzzy``), never followed; ``p`` itself a link anywhere else is refused (ConfigError):
    it is the user's, neither to write through nor to remove."""
    p = Path(p)
    for a in [*reversed(p.parents), p]:
        if a.is_symlink():
            if _inside_held(a.parent):
                a.unlink()
            elif a == p:
                raise ConfigError("out", f"{p} is a symbolic link; refusing to write through it or replace it")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputError(errno.ENOTDIR, f"cannot write into {p}: it exists and is not a directory") from None
    except OSError as e:
        raise io_error(e, p) from None
    return p


# ----------------------------------------------------------------------------- claiming

class OutDir:
    """A claimed output directory: ``path``, whether this run ``created`` it, and its lock.

    A context manager: the lock is released on exit; on a ConfigError (bad
    input found after the claim) or an interruption before anything was
    written, a directory this run created is removed again (if still empty).
    """

    def __init__(self, path: Path, created: bool, fd: int, parents: Iterable[Path] = ()):
        self.path = path
        self.created = created
        self._fd: int | None = fd
        self._parents = list(parents)        # parents this run made, deepest first

    def __fspath__(self) -> str:
        return str(self.path)

    def __truediv__(self, other) -> Path:
        return self.path / other

    def release(self, abandon: bool = False) -> None:
        """Drop the lock (and the directory itself if ``abandon`` and this run made it, still empty)."""
        if self._fd is None:
            return
        lock = self.path / LOCK
        try:
            st = os.stat(lock, follow_symlinks=False)
            if st.st_ino == os.fstat(self._fd).st_ino:
                os.unlink(lock)
        except OSError:
            pass
        os.close(self._fd)
        self._fd = None
        _held.discard(os.path.realpath(self.path))
        if abandon and self.created:
            try:
                self.path.rmdir()           # only if nothing was written
            except OSError:
                pass
            else:
                if _claimed and _claimed[-1] == self.path:
                    _claimed.pop()
                _remove_empty(self._parents)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        from comet_sim.base.signals import interruption
        self.release(abandon=exc_type is not None and (issubclass(exc_type, ConfigError)
                                                       or interruption(exc) is not None))
        return False


def _lock(p: Path, field: str) -> int:
    """Open and flock ``p/LOCK``; ConfigError if another live process holds it."""
    lock = p / LOCK
    for _ in range(20):
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
        except OSError as e:
            if e.errno == errno.ELOOP:
                raise ConfigError(field, f"{lock} is a symbolic link") from None
            raise ConfigError(field, f"{p} is not writable ({e.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            try:
                pid = os.read(fd, 32).decode(errors="replace").strip() or "?"
            except OSError:
                pid = "?"
            os.close(fd)
            raise ConfigError(field, f"{p} is in use by another comet-sim run (pid {pid})") from None
        try:      # the file we locked must still be the one at the path (not unlinked by its last owner)
            same = os.stat(lock, follow_symlinks=False).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            try:
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode())
            except OSError as e:            # a full disk: no lock file of ours left behind
                with contextlib.suppress(OSError):
                    os.unlink(lock)
                os.close(fd)
                raise io_error(e, lock) from None
            return fd
        os.close(fd)
    raise ConfigError(field, f"{p}: could not take its lock")     # pragma: no cover - pathological churn


def _missing_parents(p: Path) -> list[Path]:
    """The parents of ``p`` that do not exist yet, deepest first."""
    out = []
    for a in p.parents:
        if os.path.lexists(a):
            break
        out.append(a)
    return out


def _remove_empty(dirs: Iterable[Path]) -> None:
    """``rmdir`` each of ``dirs`` in turn (deepest first), stopping at the first one not empty."""
    for d in dirs:
        try:
            d.rmdir()
        except OSError:
            return


@contextlib.contextmanager
def locked(p: str | Path, field: str = "dir"):
    """Hold the lock of an existing run directory ``p`` meanwhile (``comet-sim report`` rewriting
    its page): ConfigError if another live comet-sim run holds it."""
    p = Path(p)
    fd = _lock(p, field)
    od = OutDir(p, False, fd)
    try:
        yield p
    finally:
        od.release()


def _mkdir_new(p: Path, field: str) -> bool:
    """``mkdir p`` (parents as needed); True if made here, False if it already existed. Parents
    made here are removed again when ``p`` cannot be made."""
    made = _missing_parents(p)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        _remove_empty(made)
        raise ConfigError(field, f"cannot create {p}: {e.strerror or e}") from None
    try:
        os.mkdir(p)
        return True
    except FileExistsError:
        if not p.is_dir() or p.is_symlink():
            raise ConfigError(field, f"{p} exists and is not a directory") from None
        return False
    except OSError as e:
        _remove_empty(made)
        raise ConfigError(field, f"cannot create {p}: {e.strerror or e}") from None


def claim_out_dir(out: str | Path | None, overwrite: bool = False, *, root: str | Path = "runs",
                  markers: Iterable[str] = MARKERS, names: Iterable[str] = KNOWN_FILES,
                  field: str = "out") -> OutDir:
    """Claim a run's output directory exclusively, before simulating; returns an :class:`OutDir`.

    ``out`` None: a new ``root/<timestamp>`` (``-2``, ``-3``, ... appended on a
    collision, atomically). Otherwise ``out`` is made, or reused if it is
    empty, or (``overwrite``) if it is not; then its lock is taken. Refused
    (:class:`ConfigError`): a symbolic link or a dangling parent link, a file,
    an unwritable place, a directory in use by another run, a non-empty
    directory without ``overwrite``, an output file name taken by a directory.
    When a directory is reused the old ``markers`` (metrics.json ...) are
    removed at once, and leftover temporary files of killed runs.
    """
    if out is None:
        base = Path(root)
        check_links(base / "x", field)
        if os.path.lexists(base) and not base.is_dir():
            raise ConfigError(field, f"cannot create a run directory in {base}: not a directory")
        stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        parents = _missing_parents(base / stamp)
        i = 1
        while True:
            p = base / (stamp if i == 1 else f"{stamp}-{i}")
            if _mkdir_new(p, field):
                break
            i += 1
            if i > 10000:                                      # pragma: no cover
                raise ConfigError(field, f"no free run directory name in {base}")
        created = True
    else:
        if isinstance(out, str) and not out.strip():
            raise ConfigError(field, f"an empty path {out!r}; give a directory (without it: a new {root}/<timestamp>)")
        p = Path(out)
        check_path_length(p, field)
        check_links(p, field)
        if os.path.lexists(p) and not p.is_dir():
            raise ConfigError(field, f"{p} exists and is not a directory")
        if not p.exists():
            parent = p.parent
            while not parent.exists():
                parent = parent.parent
            if not parent.is_dir():
                raise ConfigError(field, f"cannot create {p}: {parent} is not a directory")
        made = _missing_parents(p)
        created = _mkdir_new(p, field)
        parents = made if created else []
    try:
        fd = _lock(p, field)
    except ConfigError:
        if created:
            _remove_empty([p, *parents])
        raise
    except BaseException:            # a signal while locking the directory this run has just made
        if created:
            try:
                os.unlink(p / LOCK)      # its lock file is this run's: nobody else made the directory
            except OSError:
                pass
            _remove_empty([p, *parents])
        raise
    od = OutDir(p, created, fd, parents)
    try:
        if not created:
            if not _can_write_in(p):
                raise ConfigError(field, f"{p} is not writable")
            others = [c for c in p.iterdir() if c.name != LOCK]
            if others and not overwrite:
                raise ConfigError(field, f"{p} already exists; pass --overwrite to reuse it")
            _check_names(p, names, field)
            for c in others:                 # leftovers of a killed run
                if c.name.startswith((".tmp-", ".staging-")):
                    if c.is_dir() and not c.is_symlink():
                        shutil.rmtree(c, ignore_errors=True)
                    else:
                        c.unlink(missing_ok=True)
            for m in markers:
                q = p / m
                if q.is_symlink() or q.is_file():
                    q.unlink()
        elif not _can_write_in(p):
            raise ConfigError(field, f"{p} is not writable")
    except BaseException:
        od.release(abandon=True)
        raise
    _claimed.append(p)
    _held.add(os.path.realpath(p))
    return od


def _inside_held(p: Path) -> bool:
    """Whether ``p`` is a directory this process holds, or lies inside one."""
    real = os.path.realpath(p)
    return any(real == h or real.startswith(h.rstrip(os.sep) + os.sep) for h in _held)


def holds(p: str | Path) -> bool:
    """Whether this process holds the lock of directory ``p`` (claimed and not yet released)."""
    return os.path.realpath(p) in _held


@contextlib.contextmanager
def claimed(out: str | Path, field: str = "out"):
    """``out`` for a library call that writes a run into it: claimed here
    (:func:`claim_out_dir` with ``overwrite``: a directory is reused, never a symbolic link or a
    file, never one another run holds) unless this process already holds it (the command line
    claims first); a context manager yielding the directory's path."""
    if holds(out):
        yield Path(out)
        return
    with claim_out_dir(out, overwrite=True, field=field) as od:
        yield od.path


def run_folders() -> tuple[re.Pattern, re.Pattern]:
    """The names of the run folders comet-sim itself writes inside a run directory, as patterns of
    their paths relative to it: a compare's ``<family>@<level>`` and a gyro-compare's
    ``<disturbance>/<variant>``."""
    from comet_sim.controllers.mems_afc import VARIANTS
    from comet_sim.controllers.registry import FAMILIES
    from comet_sim.plants.gyro import DISTURBANCES
    fam = "|".join(re.escape(f) for f in (*FAMILIES, "rafc-nocomp"))
    gyro = (f"(?:{'|'.join(map(re.escape, DISTURBANCES))})/(?:{'|'.join(map(re.escape, VARIANTS))})")
    return re.compile(rf"(?:{fam})@(?:\d{{1,2}}|d)"), re.compile(gyro)


def _held_elsewhere(d: Path) -> bool:
    """Whether another live process holds run directory ``d`` (its lock file is locked)."""
    try:
        fd = os.open(d / LOCK, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:
        return False                         # no lock file: nobody holds it
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        return False
    except OSError:
        return True
    finally:
        os.close(fd)


def remove_stale_runs(out: str | Path, keep: Iterable[str] = ()) -> None:
    """Remove the run folders an earlier command left in ``out`` that this one did not write
    (``keep``: their paths relative to ``out``): only folders named as comet-sim names its own
    (:func:`run_folders`: a compare's ``pid@0/``, a gyro-compare's ``f1/fuzzy/``) that hold a run's
    outcome (one of :data:`MARKERS`) and that no live run holds. Such a folder loses its comet-sim
    files (:func:`remove_stale`), then goes if that left it empty (a gyro-compare's ``f1/`` too).
    Links are never followed; every other file and folder stays, a user's of any name included."""
    out = Path(out)
    keep = {str(Path(k)) for k in keep}
    one, two = run_folders()

    def stale(d: Path, rel: str) -> bool:
        return (rel not in keep and not d.is_symlink() and d.is_dir() and not _held_elsewhere(d)
                and any((d / m).is_file() and not (d / m).is_symlink() for m in MARKERS))

    def rmdir(d: Path) -> None:
        try:
            d.rmdir()
        except OSError:                      # not empty: something of the user's is in it
            pass
    for c in sorted(out.iterdir()):
        if c.is_symlink() or not c.is_dir():
            continue
        if one.fullmatch(c.name):
            if stale(c, c.name):
                remove_stale(c, ())
                rmdir(c)
            continue
        subs = [g for g in sorted(c.iterdir()) if two.fullmatch(f"{c.name}/{g.name}")]
        gone = False
        for g in subs:
            if stale(g, f"{c.name}/{g.name}"):
                remove_stale(g, ())
                rmdir(g)
                gone = True
        if gone:                             # a gyro-compare's disturbance folder it emptied
            rmdir(c)


def remove_stale(out: str | Path, written: Iterable[str], names: Iterable[str] = KNOWN_FILES) -> list[str]:
    """Remove the files of ``names`` in ``out`` that this run did not write (a reused directory).

    Links are removed themselves, never followed; directories are left alone.
    Returns the names removed.
    """
    out = Path(out)
    keep = set(written)
    gone = []
    for n in names:
        q = out / n
        if n in keep:
            continue
        if q.is_symlink() or q.is_file():
            try:
                q.unlink()
                gone.append(n)
            except FileNotFoundError:
                pass
            except OSError as e:
                raise io_error(e, q) from None
    return gone


# ----------------------------------------------------------------------------- atomic files

def fsync_dir(d: str | Path) -> None:
    try:
        fd = os.open(d, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _fsync_path(p: str | Path) -> None:
    fd = os.open(p, os.O_RDONLY | os.O_NOFOLLOW)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def replace_into(src: str | Path, dst: str | Path) -> None:
    """``os.replace(src, dst)`` after fsync-ing ``src``; a link at ``dst`` is replaced, not followed."""
    dst = Path(dst)
    try:
        if dst.is_dir() and not dst.is_symlink():
            raise OutputError(errno.EISDIR, f"cannot write {dst}: it is a directory")
        _fsync_path(src)
        os.replace(src, dst)
    except OutputError:
        raise
    except OSError as e:
        raise io_error(e, dst) from None


@contextlib.contextmanager
def atomic_target(path: str | Path):
    """Yield a temporary path in ``path``'s directory; on success it is fsync-ed and renamed to ``path``.

    On an exception the temporary file is removed and ``path`` is untouched.
    OSErrors become :class:`OutputError`.
    """
    path = Path(path)
    if path.is_dir() and not path.is_symlink():
        raise OutputError(errno.EISDIR, f"cannot write {path}: it is a directory")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix="-" + path.name[-40:], dir=path.parent)
    except OSError as e:
        raise io_error(e, path) from None
    try:
        os.fchmod(fd, _file_mode())
    finally:
        os.close(fd)
    try:
        yield Path(tmp)
        replace_into(tmp, path)
    except OSError as e:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(e, OutputError):
            raise
        raise io_error(e, path) from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_target`)."""
    with atomic_target(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
    return Path(path)


def write_text_atomic(path: str | Path, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_target`)."""
    return write_bytes_atomic(path, text.encode(encoding))


@contextlib.contextmanager
def staging(out: str | Path):
    """A hidden temporary directory inside ``out`` (same file system: its files move in by rename)."""
    out = Path(out)
    try:
        d = Path(tempfile.mkdtemp(prefix=".staging-", dir=out))
    except OSError as e:
        raise io_error(e, out) from None
    try:
        yield d
    finally:
        shutil.rmtree(d, ignore_errors=True)


def publish(stage: str | Path, out: str | Path, names: Iterable[str], last: str | None = None) -> list[str]:
    """Move ``names`` from ``stage`` into ``out`` (each by an atomic rename), ``last`` after the rest."""
    stage, out = Path(stage), Path(out)
    names = [n for n in names if n != last] + ([last] if last else [])
    done = []
    for n in names:
        if (stage / n).is_file():
            replace_into(stage / n, out / n)
            done.append(n)
    fsync_dir(out)
    return done
