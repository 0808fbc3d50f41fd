"""A small SQLite base for the RICs' stores (A1 policies, jobs): WAL, one connection per
operation (so threads may share a store), ``BEGIN IMMEDIATE`` transactions. A store checks its
file (``PRAGMA quick_check``) when it opens, before writing anything to it."""

from __future__ import annotations

import sqlite3
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator


class StoreError(ValueError):
    """A store's file cannot be used: not SQLite, damaged or unreadable (one line naming the file)."""


class SQLiteStore:
    SCHEMA: tuple[str, ...] = ()  # statements run once when the store opens

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            with self._connect() as conn:
                rows = [str(r[0]) for r in conn.execute("PRAGMA quick_check")]
                if rows != ["ok"]:
                    found = "; ".join(rows[:3]).replace("\n", " ") + (" ..." if len(rows) > 3 else "")
                    raise StoreError(f"{self.path} is damaged (quick_check: {found})")
                conn.execute("PRAGMA journal_mode = WAL")
                for statement in self.SCHEMA:
                    conn.execute(statement)
        except sqlite3.OperationalError as err:  # locked, unreadable, ...
            raise StoreError(f"{self.path} cannot be opened: {err}") from None
        except sqlite3.DatabaseError as err:  # "file is not a database", "database disk image is malformed"
            raise StoreError(f"{self.path} is damaged: {err}") from None

    @contextmanager
    def _connect(self) -> Iterator[sqlite3.Connection]:
        conn = sqlite3.connect(self.path, timeout=30.0, isolation_level=None)
        try:
            conn.row_factory = sqlite3.Row
            yield conn
        finally:
            conn.close()

    @contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        with self._connect() as conn:
            conn.execute("BEGIN IMMEDIATE")
            try:
                yield conn
                conn.execute("COMMIT")
            except BaseException:
                conn.execute("ROLLBACK")
                raise
