"""A cache of demonstration files in the dataset's training layout: flat ``.npy`` arrays opened as read-only memory
maps, so that every process on a machine shares one copy of the data (the operating system's page cache) and a
dataset larger than the memory streams from disk.

One *entry* per set of files and loading options, a folder ``CACHE_DIR/STEM-KEY/``::

    meta.json          format, sources (path, size, sha256), options, episode names and lengths, arms, points,
                       the arrays' shapes and dtypes, the warnings the conversion gave
    point_cloud.npy    (F, N, 6) float32   (absent when loaded without point clouds)
    ee_pos.npy         (F, A, 3)           ee_rot.npy (F, A, 3, 3)   gripper.npy (F, A, 1)   action.npy (F, A, 13)

``F`` frames of all demos in file order, then demo order (the layout of :class:`sdp.data.dataset.DemoDataset`).

``KEY`` is a digest of the sources' contents (SHA-256 of each file's bytes; size and modification time alone would
take a file rewritten in place, or copied with its times kept, for the old one), of :data:`FORMAT` and of the options
that change the arrays (points and resampling, arms, point clouds or not, demos kept). Hashing reads the whole file,
so each file's digest is remembered in ``CACHE_DIR/digests/`` under its identity on disk (device, inode, size, and the
modification and change time stamps; any write to the file changes its change time, which no copy or
``touch`` can set back), and recomputed when that identity changes.

Writing is crash-safe and safe under concurrency: an entry is built in a temporary folder of its own and renamed into
place once complete (a folder that is not complete is never used; a folder renamed into place is complete); processes
that ask for the same entry at the same time queue on a lock file (``fcntl.flock``, released by the kernel when a
process dies), so one builds while the others wait, then open it. Without working locks (some network file systems)
each builds its own temporary folder and the first rename wins; the others discard theirs.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import hashlib
import json
import logging
import os
import secrets
import shutil
import socket
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sdp._atomic import atomic_write_bytes

__all__ = ["CACHE_ENV", "FORMAT", "CacheEntry", "NpyWriter", "resolve_cache_dir", "file_digest", "open_or_build",
           "entry_key", "save_npy"]

CACHE_ENV = "SDP_DATA_CACHE"
"""Environment variable: the cache folder that ``cache="auto"`` uses (default: ``.sdp_cache`` beside the first file,
or ``~/.cache/sdp/data`` where that folder cannot be written)."""

FORMAT = 1  # version of the training layout and of the conversion to it; entries of another version are not used

_OFF = ("off", "none", "no", "false", "")
_WRITE_ERRORS = (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM)
log = logging.getLogger("sdp.data")


def _writable(folder: Path) -> bool:
    """Whether ``folder`` (or the nearest existing folder above it) lets this process create files."""
    p = folder
    while not p.exists() and p != p.parent:
        p = p.parent
    return os.access(p, os.W_OK | os.X_OK)


def resolve_cache_dir(cache: str | os.PathLike | None, paths: Sequence[str | os.PathLike]) -> Path | None:
    """The cache folder that ``cache`` names for the files ``paths``, or ``None`` for no cache.

    ``"off"`` (or ``None``): no cache; ``"auto"``: ``$SDP_DATA_CACHE`` if set, else ``.sdp_cache`` beside the first
    file when that folder can be written, else ``~/.cache/sdp/data`` (``$XDG_CACHE_HOME/sdp/data``); anything else:
    that folder.
    """
    if cache is None or (isinstance(cache, str) and cache.strip().lower() in _OFF):
        return None
    if isinstance(cache, str) and cache.strip().lower() == "auto":
        env = os.environ.get(CACHE_ENV, "").strip()
        if env:
            return Path(env).expanduser()
        beside = Path(paths[0]).expanduser().resolve().parent / ".sdp_cache"
        if _writable(beside):
            return beside
        home = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
        return home / "sdp" / "data"
    return Path(cache).expanduser()


def _identity(path: Path) -> list[int]:
    st = path.stat()
    return [st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns]


def _sha256_file(path: Path, block: int = 1 << 23) -> str:
    h = hashlib.sha256()
    buf = bytearray(block)
    view = memoryview(buf)
    with open(path, "rb", buffering=0) as f:
        while n := f.readinto(buf):
            h.update(view[:n])
    return h.hexdigest()


def _name_digest(text: str, n: int = 24) -> str:
    return hashlib.sha256(text.encode()).hexdigest()[:n]


def file_digest(path: str | os.PathLike, cache_dir: str | os.PathLike) -> str:
    """SHA-256 of the bytes of ``path``, remembered in ``cache_dir/digests/`` under the file's identity on disk and
    computed again when it changes (module docstring)."""
    real = Path(path).expanduser().resolve()
    before = _identity(real)
    memo = Path(cache_dir) / "digests" / f"{_name_digest(str(real), 32)}.json"
    try:
        saved = json.loads(memo.read_text())
        if saved.get("identity") == before and saved.get("algorithm") == "sha256":
            return str(saved["digest"])
    except (OSError, ValueError, KeyError, AttributeError):
        pass
    digest = _sha256_file(real)
    if _identity(real) == before:  # not changed while it was read: remember it
        record = {"path": str(real), "identity": before, "algorithm": "sha256", "digest": digest}
        with contextlib.suppress(OSError):
            atomic_write_bytes(memo, json.dumps(record).encode())
    return digest


def entry_key(digests: Sequence[str], options: dict[str, Any]) -> str:
    """Key of the entry of sources with contents ``digests`` (in order) loaded with ``options``."""
    return _name_digest(json.dumps({"format": FORMAT, "sources": list(digests), "options": options}, sort_keys=True))


class NpyWriter:
    """Writes an ``.npy`` file of a known ``shape`` and ``dtype`` row block by row block (the rows of all blocks
    together must fill ``shape[0]``), so that an array larger than the memory is written without being held."""

    def __init__(self, path: str | os.PathLike, shape: Sequence[int], dtype: Any):
        self.path, self.shape, self.dtype = Path(path), tuple(int(s) for s in shape), np.dtype(dtype)
        self.rows = 0
        self._f = open(self.path, "wb")
        header = {"descr": np.lib.format.dtype_to_descr(self.dtype), "fortran_order": False, "shape": self.shape}
        np.lib.format.write_array_header_1_0(self._f, header)

    def append(self, block: np.ndarray) -> None:
        block = np.ascontiguousarray(block, dtype=self.dtype)
        if tuple(block.shape[1:]) != self.shape[1:] or self.rows + block.shape[0] > self.shape[0]:
            raise ValueError(f"{self.path.name}: block of shape {block.shape} does not fit rows {self.rows}.. of "
                             f"{self.shape}")
        self._f.write(block.data)
        self.rows += block.shape[0]

    def abort(self) -> None:
        """Close the file without checking that it is complete (the build failed)."""
        self._f.close()

    def close(self) -> None:
        if self._f.closed:
            return
        try:
            if self.rows != self.shape[0]:
                raise ValueError(f"{self.path.name}: {self.rows} rows written of {self.shape[0]}")
            self._f.flush()
            os.fsync(self._f.fileno())
        finally:
            self._f.close()


def save_npy(path: str | os.PathLike, array: np.ndarray) -> None:
    """Write ``array`` as an ``.npy`` file and flush it to disk."""
    w = NpyWriter(path, array.shape, array.dtype)
    w.append(array)
    w.close()


@dataclasses.dataclass
class CacheEntry:
    """An opened entry: its folder, its ``meta.json`` and its arrays (read-only ``np.memmap`` objects)."""

    path: Path
    meta: dict[str, Any]
    arrays: dict[str, np.ndarray]
    built: bool = False  # this call built it

    @property
    def nbytes(self) -> int:
        return int(sum(a.nbytes for a in self.arrays.values()))


def _open_entry(folder: Path) -> CacheEntry | None:
    """The entry in ``folder``, or ``None`` when it is missing, of another :data:`FORMAT`, or its arrays do not match
    its ``meta.json``."""
    try:
        meta = json.loads((folder / "meta.json").read_text())
        if meta.get("format") != FORMAT:
            return None
        arrays = {}
        for name, spec in meta["arrays"].items():
            a = np.load(folder / f"{name}.npy", mmap_mode="r")
            if list(a.shape) != spec["shape"] or str(a.dtype) != spec["dtype"]:
                return None
            arrays[name] = a
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return CacheEntry(folder, meta, arrays)


@contextlib.contextmanager
def _locked(lock_path: Path) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``lock_path`` (waiting for it); without ``fcntl`` or where the file system
    refuses locks, go on without one."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    try:
        lock_path.parent.mkdir(parents=True, exist_ok=True)
        f = open(lock_path, "a+b")
    except OSError as e:  # a read-only cache folder (entries built elsewhere): nothing will be written
        log.info("no lock file %s (%s); going on without one", lock_path, e)
        yield
        return
    with f:
        try:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                log.info("waiting for another process that builds the data cache (%s)", lock_path)
                fcntl.flock(f, fcntl.LOCK_EX)
        except OSError as e:  # no locks here (ENOLCK): the rename still decides
            log.warning("no lock on %s (%s); building without one", lock_path, e)
            yield
            return
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_stale_temporaries(cache_dir: Path, name: str) -> None:
    """Delete the temporary folders of ``name`` left by processes of this host that died while building."""
    prefix = f".tmp-{name}-{socket.gethostname()}-"
    for tmp in cache_dir.glob(f"{prefix}*"):
        try:
            pid = int(tmp.name[len(prefix):].split("-")[0])
        except ValueError:
            continue
        if pid != os.getpid() and not _pid_alive(pid):
            shutil.rmtree(tmp, ignore_errors=True)


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _build_entry(cache_dir: Path, final: Path, sources: list[Path], identities: list, digests: list[str],
                 options: dict[str, Any], build: Callable[[Path], dict[str, Any]]) -> None:
    """Build the entry ``final`` in a temporary folder beside it, then rename it into place (under the entry's
    lock; :func:`open_or_build`)."""
    name = final.name
    tmp = cache_dir / f".tmp-{name}-{socket.gethostname()}-{os.getpid()}-{secrets.token_hex(4)}"
    try:
        tmp.mkdir()
        extra = build(tmp)
        if [_identity(s) for s in sources] != identities:
            changed = [str(s) for s, i in zip(sources, identities) if _identity(s) != i]
            raise RuntimeError(f"{', '.join(changed)} changed while its data cache was built (a collection still "
                               f"writing it?); run again once it is finished")
        arrays = {}
        for npy in sorted(tmp.glob("*.npy")):
            a = np.load(npy, mmap_mode="r")
            arrays[npy.stem] = {"shape": list(a.shape), "dtype": str(a.dtype)}
            del a
        meta = {"format": FORMAT, "sources": [{"path": str(s), "size": i[2], "sha256": d}
                                              for s, i, d in zip(sources, identities, digests)],
                "options": options, "arrays": arrays, **extra}
        atomic_write_bytes(tmp / "meta.json", json.dumps(meta, indent=1).encode())
        _fsync_dir(tmp)
        try:
            os.rename(tmp, final)
        except OSError:  # another process (without a working lock) was first: use its entry
            if _open_entry(final) is None:
                raise
            shutil.rmtree(tmp, ignore_errors=True)
        _fsync_dir(cache_dir)
    except OSError as e:
        shutil.rmtree(tmp, ignore_errors=True)
        if e.errno not in _WRITE_ERRORS:  # a source that cannot be read: its own message
            raise
        raise OSError(e.errno, f"cannot write the data cache entry {final} ({e}); free space there, choose "
                               f"another folder (cache=PATH, --data-cache PATH or ${CACHE_ENV}) or turn the cache "
                               f"off") from e
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def open_or_build(cache_dir: str | os.PathLike, paths: Sequence[str | os.PathLike], options: dict[str, Any],
                  build: Callable[[Path], dict[str, Any]]) -> CacheEntry:
    """The entry of the files ``paths`` loaded with ``options`` (JSON values) in ``cache_dir``, built first if it is
    not there.

    ``build(folder)`` writes the arrays into the empty temporary ``folder`` (``NAME.npy``, one per array) and returns
    what ``meta.json`` adds to the sources and options (episode names, lengths, ...). It runs once per entry on a
    machine at a time (module docstring); an exception leaves nothing behind.

    Raises ``OSError`` naming the folder when the cache cannot be written (no space, no permission), and
    ``RuntimeError`` when a source file changed while its entry was built.
    """
    cache_dir = Path(cache_dir).expanduser()
    sources = [Path(p).expanduser().resolve() for p in paths]
    lock_name = _name_digest(json.dumps([[str(s) for s in sources], options], sort_keys=True))
    lock = cache_dir / "locks" / f"{lock_name}.lock"
    try:
        cache_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OSError(f"cannot create the data cache folder {cache_dir} ({e}); choose another one (cache=PATH, "
                      f"--data-cache PATH or ${CACHE_ENV}) or turn the cache off") from e
    with _locked(lock):
        identities = [_identity(s) for s in sources]
        digests = [file_digest(s, cache_dir) for s in sources]
        stem = sources[0].stem[:40] + (f"+{len(sources) - 1}" if len(sources) > 1 else "")
        name = f"{stem}-{entry_key(digests, options)}"
        final = cache_dir / name
        entry = _open_entry(final)
        if entry is not None:
            return entry
        if final.exists():  # damaged or of another format: set it aside, then build anew
            trash = cache_dir / f".trash-{name}-{secrets.token_hex(4)}"
            with contextlib.suppress(OSError):
                final.rename(trash)
            shutil.rmtree(trash, ignore_errors=True)
        _remove_stale_temporaries(cache_dir, name)
        _build_entry(cache_dir, final, sources, identities, digests, options, build)
        entry = _open_entry(final)
        if entry is None:  # pragma: no cover - renamed complete, so only outside interference gets here
            raise OSError(f"data cache entry {final} cannot be read back")
        entry.built = True
        return entry
