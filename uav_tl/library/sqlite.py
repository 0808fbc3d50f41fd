"""The model library on disk: an SQLite index plus one safetensors file per model.

Layout: ``root/index.sqlite`` (WAL journal) and ``root/weights/<id>.safetensors``.

Durability. ``add`` writes the weight file first (temporary file, fsync, rename, fsync of the
directory) and only then inserts the index row, in one ``BEGIN IMMEDIATE`` transaction that also
assigns the version, committed with ``synchronous=FULL``. So a writer killed at any moment, or a
power cut, leaves the index as it was before or after the add; every row points at a complete,
synced file. What can be left behind is harmless: a weight file without a row, or a temporary
``.<id>.safetensors.*.tmp``; nothing reads them and :meth:`SQLiteLibrary.gc` removes them.
Weight files are never changed once written (their names are fresh uuids), so readers in other
processes need no lock. Each operation opens its own connection, so instances may be shared by
threads and copied to other processes. WAL needs a local file system (not NFS).

Read-only. An existing library whose folder or index this process may not write (a read-only
mount) is opened read-only: SQLite ``mode=ro`` (``immutable=1`` where a WAL file cannot be set up
beside it), no journal switch, no schema writes. Listing, weights and selection work; writes
raise :class:`~uav_tl.library.store.ReadOnlyLibrary`.
"""

from __future__ import annotations

import errno
import hashlib
import json
import math
import os
import sqlite3
import stat
import threading
import time
import uuid
from contextlib import contextmanager
from dataclasses import fields
from pathlib import Path
from typing import Iterator, Optional

import safetensors.torch
import torch

from uav_tl.atomic import atomic_write
from uav_tl.library.store import (
    DamagedWeights,
    HistoryRecord,
    LibraryError,
    MissingWeights,
    ModelEntry,
    ModelStore,
    ReadOnlyLibrary,
    check_weights,
    checked_entry,
    network_shapes,
)

SCHEMA_VERSION = 1
BUSY_TIMEOUT_S = 30.0
ORPHAN_MIN_AGE_S = 60.0  # longer than a writer may wait for the lock between its file and its row
JSON_FIELDS = frozenset({"features", "config", "curve", "network", "extra"})
MODEL_COLUMNS = tuple(f.name for f in fields(ModelEntry))
_PINNED = threading.local()  # per thread: {id(library): the connection of its read_snapshot()}
HISTORY_COLUMNS = tuple(f.name for f in fields(HistoryRecord))

SCHEMA = (
    "CREATE TABLE schema_version (version INTEGER NOT NULL)",
    """CREATE TABLE models (
        seq INTEGER PRIMARY KEY AUTOINCREMENT, id TEXT NOT NULL UNIQUE, city TEXT NOT NULL,
        kind TEXT NOT NULL, version INTEGER NOT NULL, features TEXT NOT NULL, config TEXT NOT NULL,
        seed INTEGER NOT NULL, strategy TEXT NOT NULL, parent_id TEXT, t_adapt_episodes INTEGER,
        final_success REAL, final_regret REAL, curve TEXT NOT NULL, network TEXT NOT NULL,
        created_at REAL NOT NULL, weights_sha256 TEXT NOT NULL, extra TEXT NOT NULL,
        UNIQUE (city, kind, version))""",
    """CREATE TABLE history (
        seq INTEGER PRIMARY KEY AUTOINCREMENT, source_id TEXT, source_city TEXT,
        target_city TEXT NOT NULL, strategy TEXT NOT NULL, seed INTEGER NOT NULL,
        t_adapt_episodes INTEGER, zero_shot_success REAL, final_success REAL, final_regret REAL,
        similarity REAL, scratch_baseline_episodes REAL, run_dir TEXT NOT NULL,
        created_at REAL NOT NULL, extra TEXT NOT NULL)""",
    "CREATE INDEX models_kind_city ON models (kind, city)",
    "CREATE INDEX history_target ON history (target_city)",
)


class SQLiteLibrary(ModelStore):
    """A :class:`ModelStore` in a directory; created on first open, safe for concurrent processes.

    ``read_only``: open an existing library without writing anything (None: when this process may
    not write its folder or index)."""

    def __init__(self, root: str | os.PathLike, read_only: Optional[bool] = None):
        self.root = Path(root).expanduser()
        self.index_path = self.root / "index.sqlite"
        self.weights_dir = self.root / "weights"
        if read_only is None:
            read_only = self.index_path.is_file() and not (
                os.access(self.root, os.W_OK) and os.access(self.index_path, os.W_OK)
            )
        self.read_only = bool(read_only)
        self._uri = self._read_only_uri() if self.read_only else None
        if not self.read_only:
            try:
                self.weights_dir.mkdir(parents=True, exist_ok=True)
            except OSError as err:
                raise LibraryError(f"cannot create model library at {self.root}: {err.strerror or err}") from None
        self._open_schema()

    def __repr__(self) -> str:
        return f"SQLiteLibrary({str(self.root)!r}{', read_only=True' if self.read_only else ''})"

    def add(self, entry: ModelEntry, state_dict: dict[str, torch.Tensor]) -> ModelEntry:
        self.check_writable("add a model")
        entry = checked_entry(entry)
        check_weights(entry.network, state_dict)
        values = _model_values(entry)
        entry_id = uuid.uuid4().hex
        data = _serialise(state_dict, entry_id)
        path = self._weights_path(entry_id)
        with atomic_write(path) as fh:
            fh.write(data)
        _fsync_dir(self.weights_dir)
        values.update(id=entry_id, weights_sha256=hashlib.sha256(data).hexdigest())
        try:
            with self._transaction() as conn:
                values["version"] = conn.execute(
                    "SELECT COALESCE(MAX(version), 0) + 1 FROM models WHERE city = ? AND kind = ?",
                    (entry.city, entry.kind),
                ).fetchone()[0]
                values["created_at"] = time.time()
                conn.execute(
                    f"INSERT INTO models ({', '.join(MODEL_COLUMNS)}) VALUES ({', '.join('?' * len(MODEL_COLUMNS))})",
                    [values[c] for c in MODEL_COLUMNS],
                )
        except Exception:  # not committed; an interrupt (maybe after COMMIT) leaves the file to gc()
            path.unlink(missing_ok=True)
            raise
        return _entry(values, self.index_path)

    def get(self, id: str) -> ModelEntry:
        found = self._models("WHERE id = ?", (id,))
        if not found:
            raise LibraryError(f"no model {id!r} in the library at {self.root}")
        return found[0]

    def weights_bytes(self, id: str) -> bytes:
        return self._checked(self.get(id))[0]

    def load_weights(self, id: str) -> dict[str, torch.Tensor]:
        return self._checked(self.get(id))[1]

    def _checked(self, entry: ModelEntry) -> tuple[bytes, dict[str, torch.Tensor]]:
        """The entry's weight file and its tensors, checked as at :meth:`add`: its sha256, and tensors
        that fit the entry's network with values it can hold (:func:`check_weights`). A file that fails
        is refused in one line, whatever its sha256 says (it may have been written so)."""
        data = self._checked_bytes(entry)
        path, what = self._weights_path(entry.id), _what(entry)
        try:
            tensors = safetensors.torch.load(data)
        except (safetensors.SafetensorError, ValueError, RuntimeError, OverflowError) as err:
            raise DamagedWeights(f"{what} are unreadable: {path}: {type(err).__name__}: {err}") from None
        try:
            check_weights(entry.network, tensors)
        except LibraryError as err:
            raise DamagedWeights(f"{what} are refused: {path}: {err}") from None
        return data, tensors

    def list(self, kind: Optional[str] = None, city: Optional[str] = None) -> list[ModelEntry]:
        where = [(c, v) for c, v in (("kind", kind), ("city", city)) if v is not None]
        clause = ("WHERE " + " AND ".join(f"{c} = ?" for c, _ in where)) if where else ""
        return self._models(clause, tuple(v for _, v in where))

    def __len__(self) -> int:
        with self._connection() as conn:
            return conn.execute("SELECT COUNT(*) FROM models").fetchone()[0]

    def add_history(self, record: HistoryRecord) -> None:
        self.check_writable("add a history record")
        values = {
            c: _dumps(c, getattr(record, c)) if c == "extra" else _scalar(getattr(record, c)) for c in HISTORY_COLUMNS
        }
        with self._transaction() as conn:
            if values["created_at"] is None:
                values["created_at"] = time.time()
            conn.execute(
                f"INSERT INTO history ({', '.join(HISTORY_COLUMNS)}) VALUES ({', '.join('?' * len(HISTORY_COLUMNS))})",
                [values[c] for c in HISTORY_COLUMNS],
            )

    def history(self, target_city: Optional[str] = None) -> list[HistoryRecord]:
        clause, args = ("WHERE target_city = ?", (target_city,)) if target_city is not None else ("", ())
        with self._connection() as conn:
            rows = conn.execute(f"SELECT * FROM history {clause} ORDER BY seq", args).fetchall()
        return [self._history_record(r) for r in rows]

    def _history_record(self, row) -> HistoryRecord:
        where = f"history row {row['seq']}"
        return HistoryRecord(
            **{c: _loads(row[c], self.index_path, where, c) if c == "extra" else row[c] for c in HISTORY_COLUMNS}
        )

    def gc(self, min_age_s: float = ORPHAN_MIN_AGE_S) -> list[Path]:
        """Remove weight files without an index row, and stale temporary files, older than ``min_age_s``."""
        self.check_writable("remove orphan files")
        with self._connection() as conn:
            known = {r[0] for r in conn.execute("SELECT id FROM models")}
        removed = []
        for path in self.weights_dir.iterdir():
            temporary = path.name.startswith(".") and path.name.endswith(".tmp")
            orphan = path.suffix == ".safetensors" and path.stem not in known
            try:
                if (temporary or orphan) and time.time() - path.stat().st_mtime > min_age_s:
                    path.unlink()
                    removed.append(path)
            except FileNotFoundError:  # renamed into place or removed meanwhile
                continue
        return removed

    def check(self) -> None:
        """LibraryError (one line, naming the index) unless SQLite's ``quick_check`` finds the index
        intact and every row reads (a JSON column that does not parse names its row and column)."""
        with self._connection() as conn:
            rows = [str(r[0]) for r in conn.execute("PRAGMA quick_check")]
        if rows != ["ok"]:
            found = "; ".join(rows[:3]).replace("\n", " ") + (" ..." if len(rows) > 3 else "")
            raise LibraryError(f"model library index {self.index_path} is damaged (quick_check: {found})")
        self.list()
        self.history()

    def check_writable(self, what: str) -> None:
        if self.read_only:
            raise ReadOnlyLibrary(f"the model library at {self.root} is read-only: cannot {what}")

    def _checked_bytes(self, entry: ModelEntry) -> bytes:
        """The entry's stored safetensors file, checked against its recorded sha256. Only a regular
        file of at most :func:`max_weights_bytes` is read (a symlink to ``/dev/zero`` or a huge file
        is refused before a byte is read or hashed)."""
        path = self._weights_path(entry.id)
        try:
            data = read_bounded(path, max_weights_bytes(entry.network))
        except OSError as err:
            error = MissingWeights if isinstance(err, FileNotFoundError) else DamagedWeights
            raise error(f"{_what(entry)} cannot be read: {path}: {err.strerror or err}") from None
        if hashlib.sha256(data).hexdigest() != entry.weights_sha256:
            raise DamagedWeights(f"{_what(entry)} are damaged: {path} does not match its recorded sha256")
        return data

    def _weights_path(self, entry_id: str) -> Path:
        return self.weights_dir / f"{entry_id}.safetensors"

    def _models(self, clause: str, args: tuple) -> list[ModelEntry]:
        with self._connection() as conn:
            rows = conn.execute(f"SELECT * FROM models {clause} ORDER BY seq", args).fetchall()
        return [_entry({c: r[c] for c in MODEL_COLUMNS}, self.index_path) for r in rows]

    @contextmanager
    def read_snapshot(self) -> Iterator[None]:
        """Inside the block, this thread's reads of the library see one state of it: one SQLite read
        transaction (in WAL mode a snapshot, which writers neither wait for nor change)."""
        pinned = _PINNED.__dict__.setdefault("connections", {})
        if id(self) in pinned:  # nested: the outer snapshot
            yield
            return
        with self._connection() as conn:
            conn.execute("BEGIN")
            conn.execute("SELECT COUNT(*) FROM schema_version").fetchone()  # the first read starts the snapshot
            pinned[id(self)] = conn
            try:
                yield
            finally:
                del pinned[id(self)]
                conn.execute("ROLLBACK")

    @contextmanager
    def _connection(self) -> Iterator[sqlite3.Connection]:
        """A fresh autocommit connection (inside :meth:`read_snapshot`, its connection); sqlite errors
        come out as one-line LibraryErrors."""
        pinned = getattr(_PINNED, "connections", {}).get(id(self))
        if pinned is not None:
            try:
                yield pinned
            except sqlite3.Error as err:
                raise LibraryError(f"model library index {self.index_path}: {err} ({type(err).__name__})") from None
            return
        conn = None
        try:
            if self._uri is not None:
                conn = sqlite3.connect(self._uri, uri=True, timeout=BUSY_TIMEOUT_S, isolation_level=None)
            else:
                conn = sqlite3.connect(self.index_path, timeout=BUSY_TIMEOUT_S, isolation_level=None)
                conn.execute("PRAGMA synchronous = FULL")
            conn.row_factory = sqlite3.Row
            yield conn
        except sqlite3.Error as err:
            raise LibraryError(f"model library index {self.index_path}: {err} ({type(err).__name__})") from None
        finally:
            if conn is not None:
                conn.close()

    @contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        """A write transaction that holds the write lock from its start (so reads inside it are current)."""
        with self._connection() as conn:
            conn.execute("BEGIN IMMEDIATE")
            try:
                yield conn
                conn.execute("COMMIT")
            except BaseException:
                if conn.in_transaction:
                    conn.execute("ROLLBACK")
                raise

    def _switch_to_wal(self) -> None:
        """``PRAGMA journal_mode = WAL`` (persistent: set once, with the tables). Changing the mode
        needs the file to itself and SQLite answers "database is locked" at once, without its busy
        handler, while another process holds it (several opening a new library together): retry
        until the busy timeout."""
        deadline = time.monotonic() + BUSY_TIMEOUT_S
        while True:
            try:
                with self._connection() as conn:
                    conn.execute("PRAGMA journal_mode = WAL")
                return
            except LibraryError as err:
                if "locked" not in str(err) or time.monotonic() > deadline:
                    raise
                time.sleep(0.05)

    def _read_only_uri(self) -> str:
        """``mode=ro``; where SQLite cannot open a WAL-mode index so (no ``-wal`` file, and a folder
        it may not create one in: a read-only mount), ``immutable=1`` as well."""
        if not self.index_path.is_file():
            raise LibraryError(f"no model library at {self.root} to open read-only (no {self.index_path.name})")
        uri = f"{self.index_path.resolve().as_uri()}?mode=ro"
        try:
            conn = sqlite3.connect(uri, uri=True, timeout=BUSY_TIMEOUT_S)
            try:
                conn.execute("SELECT COUNT(*) FROM sqlite_master").fetchone()
            finally:
                conn.close()
        except sqlite3.OperationalError as err:
            if self.index_path.with_name(self.index_path.name + "-wal").exists():
                # a writer's log is there, which an immutable view would not read
                raise LibraryError(f"model library index {self.index_path}: {err} (opened read-only)") from None
            uri += "&immutable=1"
        except sqlite3.Error:
            pass  # not SQLite, damaged: _open_schema says so
        return uri

    def _open_schema(self) -> None:
        """Refuse foreign or newer files; in an empty file switch to WAL and create the tables."""
        found = self._schema_version()
        if found is None and self.read_only:
            raise LibraryError(f"the model library at {self.root} is empty and read-only: it cannot be created")
        if found is None:
            self._switch_to_wal()
            with self._transaction() as conn:  # re-checked under the write lock: the first opener creates
                if self._schema_version(conn) is None:
                    for statement in SCHEMA:
                        conn.execute(statement)
                    conn.execute("INSERT INTO schema_version (version) VALUES (?)", (SCHEMA_VERSION,))
            found = self._schema_version()
        if found != SCHEMA_VERSION:
            raise LibraryError(
                f"model library {self.root} has schema version {found}, this code reads version {SCHEMA_VERSION}"
            )

    def _schema_version(self, conn: Optional[sqlite3.Connection] = None) -> Optional[int]:
        """The stored schema version; None for an empty file; LibraryError for another database."""
        if conn is None:
            with self._connection() as fresh:
                return self._schema_version(fresh)
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if "schema_version" not in tables:
            if tables:
                raise LibraryError(
                    f"{self.index_path} is an SQLite database but not a model library "
                    f"(tables: {', '.join(sorted(tables))})"
                )
            return None
        return conn.execute("SELECT MAX(version) FROM schema_version").fetchone()[0]


def open_library(path: str | os.PathLike | None = None, read_only: Optional[bool] = None) -> SQLiteLibrary:
    """The library at ``path``, else ``$UAV_TL_LIBRARY``, else ``$XDG_DATA_HOME/uav-tl/library``
    (``~/.local/share/uav-tl/library``); ``read_only`` as for :class:`SQLiteLibrary`."""
    if path is None:
        path = os.environ.get("UAV_TL_LIBRARY") or (
            Path(os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share") / "uav-tl" / "library"
        )
    return SQLiteLibrary(path, read_only=read_only)


HEADER_BYTES_PER_TENSOR = 1024  # a safetensors header's JSON per tensor (name, dtype, shape, offsets) is far less
HEADER_BYTES = 64 * 1024  # the header's length, metadata and slack


def max_weights_bytes(network: dict) -> int:
    """The largest weight file the network ``network`` can have: its parameters in the widest
    dtype a weight may have (float64) plus a safetensors header. A network that describes no
    network (a damaged index row) bounds nothing more than the header."""
    try:
        shapes = network_shapes(network)
    except LibraryError:
        return HEADER_BYTES
    numel = sum(math.prod(shape) for shape in shapes.values())
    return 8 * numel + HEADER_BYTES_PER_TENSOR * len(shapes) + HEADER_BYTES


def read_bounded(path: Path, limit: int) -> bytes:
    """The bytes of the regular file ``path``, at most ``limit`` of them; OSError (EINVAL or EFBIG,
    one line) for anything else: a device, a pipe or a folder (a symlink is followed to what it
    names), or a file over the limit. Opened without blocking (a FIFO) and never read past the limit."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise OSError(errno.EINVAL, "not a regular file", str(path))
        if st.st_size > limit:
            raise OSError(errno.EFBIG, f"{st.st_size} bytes, more than the {limit} its network can have", str(path))
        with os.fdopen(os.dup(fd), "rb") as fh:
            data = fh.read(limit + 1)
    finally:
        os.close(fd)
    if len(data) > limit:  # grew while read
        raise OSError(errno.EFBIG, f"more than the {limit} bytes its network can have", str(path))
    return data


def _what(entry: ModelEntry) -> str:
    return f"weights of model {entry.id} ({entry.kind} {entry.city} v{entry.version})"


def _model_values(entry: ModelEntry) -> dict:
    return {c: _dumps(c, getattr(entry, c)) if c in JSON_FIELDS else _scalar(getattr(entry, c)) for c in MODEL_COLUMNS}


def _scalar(value):
    """numpy / torch scalars as Python numbers, which sqlite can bind."""
    return value.item() if hasattr(value, "item") else value


def _entry(stored: dict, index: Path) -> ModelEntry:
    row = f"model {stored['id']}"
    return ModelEntry(**{c: _loads(v, index, row, c) if c in JSON_FIELDS else v for c, v in stored.items()})


def _loads(text: str, index: Path, row: str, column: str):
    """A JSON column's value; LibraryError (one line naming the index, the row and the column) if it
    does not parse: a row damaged or edited by hand, which SQLite's quick_check does not see."""
    try:
        return json.loads(text)
    except (TypeError, ValueError) as err:
        raise LibraryError(
            f"model library index {index}: {row} is damaged: its {column} column is not valid JSON ({err}); "
            "remove or repair the row"
        ) from None


def _dumps(name: str, value) -> str:
    def plain(obj):
        if hasattr(obj, "tolist"):  # numpy scalars and arrays, tensors
            return obj.tolist()
        if isinstance(obj, os.PathLike):
            return os.fspath(obj)
        raise TypeError(f"{type(obj).__name__} is not JSON serialisable")

    try:
        return json.dumps(value, default=plain)
    except (TypeError, ValueError) as err:
        raise LibraryError(f"model library field {name!r} cannot be stored as JSON: {err}") from None


def _serialise(state_dict: dict[str, torch.Tensor], entry_id: str) -> bytes:
    """safetensors bytes of ``state_dict`` (checked by :func:`check_weights`; CPU copies, so shared
    or strided tensors are fine)."""
    tensors = {k: v.detach().cpu().clone(memory_format=torch.contiguous_format) for k, v in state_dict.items()}
    return safetensors.torch.save(tensors, metadata={"uav_tl_model": entry_id})


def _fsync_dir(path: Path) -> None:
    """Make a rename in ``path`` durable (POSIX; a no-op elsewhere)."""
    if os.name == "posix":
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
