"""The Non-RT RIC's job table in SQLite: queued -> running -> done | failed, with logs.

A job is claimed (queued -> running, ``attempts`` + 1) in one ``BEGIN IMMEDIATE`` transaction, so
two workers never take the same job. A worker finishes or fails only the attempt it claimed
(``attempts`` must still match), so a stale worker cannot overwrite a retried job. At start-up,
:meth:`JobStore.recover` puts back the jobs a dead service left ``running``: retried (queued
again) while ``attempts < max_attempts``, else failed with the reason.
"""

from __future__ import annotations

import json
import sqlite3
import time
import uuid
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Optional

from uav_tl.oran.sqlite_store import SQLiteStore

KINDS = ("tl", "cl")
STATES = ("queued", "running", "done", "failed")
LOG_LIMIT = 256 * 1024  # characters of log kept per job (the newest)
INTERRUPTED = "interrupted by a restart"


@dataclass
class Job:
    id: str
    kind: str
    state: str
    params: dict
    attempts: int
    max_attempts: int
    error: Optional[str]
    result: Optional[dict]
    log: str
    created_at: float
    started_at: Optional[float]
    finished_at: Optional[float]
    updated_at: float
    # its row's params or result column does not parse: shown as failed (error says why), never run
    damaged: bool = field(default=False, repr=False)

    def as_dict(self, with_log: bool = True) -> dict:
        d = asdict(self)
        del d["damaged"]
        if not with_log:
            d["log"] = ""
        return d

    @property
    def finished(self) -> bool:
        return self.state in ("done", "failed")


class JobStore(SQLiteStore):
    """Jobs in ``path`` (SQLite, WAL); one connection per operation, so threads may share it."""

    SCHEMA = (
        """CREATE TABLE IF NOT EXISTS jobs (
        seq INTEGER PRIMARY KEY AUTOINCREMENT, id TEXT NOT NULL UNIQUE, kind TEXT NOT NULL,
        state TEXT NOT NULL, params TEXT NOT NULL, attempts INTEGER NOT NULL DEFAULT 0,
        max_attempts INTEGER NOT NULL, error TEXT, result TEXT, log TEXT NOT NULL DEFAULT '',
        created_at REAL NOT NULL, started_at REAL, finished_at REAL, updated_at REAL NOT NULL)""",
        "CREATE INDEX IF NOT EXISTS jobs_state ON jobs (state, seq)",
    )

    # writes ---------------------------------------------------------------------------------
    def submit(self, kind: str, params: dict, max_attempts: int = 2) -> Job:
        if kind not in KINDS:
            raise ValueError(f"job kind must be one of {KINDS}, got {kind!r}")
        now, job_id = time.time(), uuid.uuid4().hex
        with self._connect() as conn:
            conn.execute(
                "INSERT INTO jobs (id, kind, state, params, max_attempts, log, created_at, updated_at) "
                "VALUES (?, ?, 'queued', ?, ?, ?, ?, ?)",
                (job_id, kind, json.dumps(params), max_attempts, _line(now, "queued"), now, now),
            )
        return self.get(job_id)

    def claim(self) -> Optional[Job]:
        """The oldest queued job, now running (attempts + 1); None when none is queued."""
        with self._transaction() as conn:
            row = conn.execute("SELECT id, attempts FROM jobs WHERE state = 'queued' ORDER BY seq LIMIT 1").fetchone()
            if row is None:
                return None
            now = time.time()
            conn.execute(
                "UPDATE jobs SET state = 'running', attempts = attempts + 1, started_at = ?, "
                "updated_at = ?, log = substr(log || ?, ?) WHERE id = ?",
                (now, now, _line(now, f"running (attempt {row['attempts'] + 1})"), -LOG_LIMIT, row["id"]),
            )
        return self.get(row["id"])

    def append_log(self, job_id: str, text: str) -> None:
        if text:
            with self._connect() as conn:
                conn.execute(
                    "UPDATE jobs SET log = substr(log || ?, ?), updated_at = ? WHERE id = ?",
                    (text, -LOG_LIMIT, time.time(), job_id),
                )

    def finish(self, job_id: str, attempt: int, result: dict) -> bool:
        return self._end(job_id, attempt, "done", None, result)

    def fail(self, job_id: str, attempt: Optional[int], error: str) -> bool:
        """Fail the job's ``attempt`` (None: whatever its state, unless finished, e.g. a cancel)."""
        return self._end(job_id, attempt, "failed", error, None)

    def _end(
        self, job_id: str, attempt: Optional[int], state: str, error: Optional[str], result: Optional[dict]
    ) -> bool:
        now = time.time()
        note = f"{state}" + (f": {error}" if error else "")
        where = "state = 'running' AND attempts = ?" if attempt is not None else "state IN ('queued', 'running')"
        args = (attempt,) if attempt is not None else ()
        with self._connect() as conn:
            cur = conn.execute(
                f"UPDATE jobs SET state = ?, error = ?, result = ?, finished_at = ?, updated_at = ?, "
                f"log = substr(log || ?, ?) WHERE id = ? AND {where}",
                (
                    state,
                    error,
                    json.dumps(result) if result is not None else None,
                    now,
                    now,
                    _line(now, note),
                    -LOG_LIMIT,
                    job_id,
                    *args,
                ),
            )
            return cur.rowcount > 0

    def recover(self) -> list[Job]:
        """After a restart: jobs left running are retried, or failed once out of attempts."""
        changed = []
        with self._transaction() as conn:
            rows = conn.execute("SELECT id, attempts, max_attempts FROM jobs WHERE state = 'running'").fetchall()
            now = time.time()
            for r in rows:
                if r["attempts"] < r["max_attempts"]:
                    note = (
                        f"{INTERRUPTED} during attempt {r['attempts']}; queued again "
                        f"({r['max_attempts']} attempts allowed)"
                    )
                    conn.execute(
                        "UPDATE jobs SET state = 'queued', updated_at = ?, log = substr(log || ?, ?) WHERE id = ?",
                        (now, _line(now, note), -LOG_LIMIT, r["id"]),
                    )
                else:
                    error = f"{INTERRUPTED} during attempt {r['attempts']} of {r['max_attempts']}"
                    conn.execute(
                        "UPDATE jobs SET state = 'failed', error = ?, finished_at = ?, updated_at = ?, "
                        "log = substr(log || ?, ?) WHERE id = ?",
                        (error, now, now, _line(now, f"failed: {error}"), -LOG_LIMIT, r["id"]),
                    )
                changed.append(r["id"])
        return [self.get(i) for i in changed]

    # reads ----------------------------------------------------------------------------------
    def get(self, job_id: str) -> Optional[Job]:
        with self._connect() as conn:
            row = conn.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return _job(row, self.path) if row else None

    def list(self, state: Optional[str] = None, kind: Optional[str] = None, limit: int = 100) -> list[Job]:
        where = [(c, v) for c, v in (("state", state), ("kind", kind)) if v is not None]
        clause = ("WHERE " + " AND ".join(f"{c} = ?" for c, _ in where)) if where else ""
        with self._connect() as conn:
            rows = conn.execute(
                f"SELECT * FROM jobs {clause} ORDER BY seq DESC LIMIT ?", (*[v for _, v in where], limit)
            ).fetchall()
        return [_job(r, self.path) for r in rows]

    def counts(self) -> dict[str, int]:
        with self._connect() as conn:
            found = dict(conn.execute("SELECT state, COUNT(*) FROM jobs GROUP BY state").fetchall())
        return {s: int(found.get(s, 0)) for s in STATES}


def _line(t: float, text: str) -> str:
    return f"[{time.strftime('%Y-%m-%d %H:%M:%S', time.localtime(t))}] job {text}\n"


def _job(row: sqlite3.Row, store: Path) -> Job:
    """The job of a row. A row whose params or result column is not valid JSON (damaged, or edited
    by hand) does not stop a listing, which an operator needs most then: the job is shown failed,
    without them, its error naming the store, the job and the column (the row is left as it is;
    the job worker fails a queued one with that reason instead of running it)."""
    params, bad_params = _json_column(row["params"], {})
    result, bad_result = _json_column(row["result"], None) if row["result"] else (None, None)
    damage = [
        f"its {c} column is not valid JSON ({why})"
        for c, why in (("params", bad_params), ("result", bad_result))
        if why
    ]
    return Job(
        id=row["id"],
        kind=row["kind"],
        state="failed" if damage else row["state"],
        params=params,
        attempts=row["attempts"],
        max_attempts=row["max_attempts"],
        error=f"job store {store}: job {row['id']} is damaged: {'; '.join(damage)}" if damage else row["error"],
        result=result,
        log=row["log"],
        created_at=row["created_at"],
        started_at=row["started_at"],
        finished_at=row["finished_at"],
        updated_at=row["updated_at"],
        damaged=bool(damage),
    )


def _json_column(text: str, fallback):
    """``(value, None)``, or ``(fallback, why)`` if ``text`` is not JSON."""
    try:
        return json.loads(text), None
    except (TypeError, ValueError) as err:
        return fallback, str(err)
