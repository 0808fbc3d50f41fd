"""An A1-style policy interface, shaped after the O-RAN SC A1 mediator's API.

* Policy types have an integer id (1 .. 2**31 - 1), a name, a description and a ``create_schema``
  (JSON schema). They are registered by the xApp that enforces them, as in the RIC, where the
  A1 mediator learns them from the xApps; this service has one, :data:`MODEL_SELECTION`.
* Policy instances are JSON bodies of a type, created, replaced and deleted by id; they are kept
  in SQLite, so they survive a restart.
* Status (``ENFORCED`` / ``NOT_ENFORCED``, with an A1 ``enforceReason``) is what the enforcing
  xApp reports after every change.

The model-selection type: tau, the similarity weights (hand-set or ``"learned"`` from the
library's transfer history) and the fallback rule below tau. With several instances, the one
created or replaced last that can be applied is in effect; the others are NOT_ENFORCED, saying
why. Without instances the defaults apply (tau 0.6, equal weights, fallback M_G; docs/method.md §4.3, §6).
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from dataclasses import dataclass
from typing import Optional, Protocol

from pydantic import BaseModel, TypeAdapter, ValidationError

from uav_tl.oran.errors import Invalid, NotFound
from uav_tl.oran.schemas import EntityId, ModelSelectionPolicy, parse
from uav_tl.oran.sqlite_store import SQLiteStore

MODEL_SELECTION_TYPE_ID = 30001
POLICY_TYPE_ID_MAX = 2**31 - 1
REASONS = ("SCOPE_NOT_APPLICABLE", "STATEMENT_NOT_APPLICABLE", "OTHER_REASON")


@dataclass(frozen=True)
class PolicyType:
    policy_type_id: int
    name: str
    description: str
    model: type[BaseModel]  # validates instances; its JSON schema is the type's create_schema

    def create_schema(self) -> dict:
        schema = self.model.model_json_schema()
        return {"$schema": "https://json-schema.org/draft/2020-12/schema", **schema}

    def validate(self, body) -> dict:
        """The instance body checked and completed with defaults; Invalid (422) if it does not fit."""
        if not isinstance(body, dict):
            raise Invalid(f"a {self.name} policy instance must be a JSON object, not {type(body).__name__}")
        return parse(self.model, body).model_dump(mode="json")

    def describe(self) -> dict:
        return {
            "policy_type_id": self.policy_type_id,
            "name": self.name,
            "description": self.description,
            "create_schema": self.create_schema(),
        }


MODEL_SELECTION = PolicyType(
    MODEL_SELECTION_TYPE_ID,
    "uav_tl_model_selection",
    "How the Near-RT RIC's selection xApp picks the model a UAV starts from in a new city: tau, the "
    "similarity weights (hand-set or learned from transfer outcomes) and the fallback rule below tau.",
    ModelSelectionPolicy,
)


@dataclass
class PolicyInstance:
    policy_type_id: int
    policy_instance_id: str
    body: dict
    created_at: float
    updated_at: float
    revision: int  # grows with every create or replace, over all instances


@dataclass(frozen=True)
class PolicyStatus:
    enforced: bool
    reason: Optional[str] = None  # one of REASONS when not enforced
    detail: str = ""

    def __post_init__(self):
        if self.reason is not None and self.reason not in REASONS:
            raise ValueError(f"enforceReason must be one of {REASONS}, got {self.reason!r}")


class PolicyHandler(Protocol):
    """What an xApp that enforces a policy type implements."""

    def enforce(self, instances: list[PolicyInstance]) -> dict[str, PolicyStatus]:
        """Apply the instances (oldest revision first); return every instance's status."""


class PolicyStore(SQLiteStore):
    """Policy instances in SQLite (one connection per operation; safe across threads)."""

    SCHEMA = (
        """CREATE TABLE IF NOT EXISTS policies (
        policy_type_id INTEGER NOT NULL, policy_instance_id TEXT NOT NULL, body TEXT NOT NULL,
        created_at REAL NOT NULL, updated_at REAL NOT NULL, revision INTEGER NOT NULL,
        PRIMARY KEY (policy_type_id, policy_instance_id))""",
    )

    def put(self, type_id: int, instance_id: str, body: dict) -> tuple[PolicyInstance, bool]:
        """Create or replace; returns the instance and whether it was new."""
        now = time.time()
        with self._transaction() as conn:
            rev = conn.execute("SELECT COALESCE(MAX(revision), 0) + 1 FROM policies").fetchone()[0]
            old = conn.execute(
                "SELECT created_at FROM policies WHERE policy_type_id = ? AND policy_instance_id = ?",
                (type_id, instance_id),
            ).fetchone()
            created = old["created_at"] if old else now
            conn.execute(
                "INSERT OR REPLACE INTO policies VALUES (?, ?, ?, ?, ?, ?)",
                (type_id, instance_id, json.dumps(body), created, now, rev),
            )
        return PolicyInstance(type_id, instance_id, body, created, now, rev), old is None

    def get(self, type_id: int, instance_id: str) -> Optional[PolicyInstance]:
        with self._connect() as conn:
            row = conn.execute(
                "SELECT * FROM policies WHERE policy_type_id = ? AND policy_instance_id = ?", (type_id, instance_id)
            ).fetchone()
        return _instance(row) if row else None

    def delete(self, type_id: int, instance_id: str) -> bool:
        with self._connect() as conn:
            cur = conn.execute(
                "DELETE FROM policies WHERE policy_type_id = ? AND policy_instance_id = ?", (type_id, instance_id)
            )
            return cur.rowcount > 0

    def list(self, type_id: int) -> list[PolicyInstance]:
        with self._connect() as conn:
            rows = conn.execute(
                "SELECT * FROM policies WHERE policy_type_id = ? ORDER BY revision", (type_id,)
            ).fetchall()
        return [_instance(r) for r in rows]


def _instance(row: sqlite3.Row) -> PolicyInstance:
    return PolicyInstance(
        row["policy_type_id"],
        row["policy_instance_id"],
        json.loads(row["body"]),
        row["created_at"],
        row["updated_at"],
        row["revision"],
    )


class A1Mediator:
    """Policy types, their instances and statuses; it hands every change to the type's handler."""

    def __init__(self, store: PolicyStore):
        self.store = store
        self._types: dict[int, PolicyType] = {}
        self._handlers: dict[int, PolicyHandler] = {}
        self._status: dict[tuple[int, str], PolicyStatus] = {}
        self._lock = threading.RLock()

    def register(self, policy_type: PolicyType, handler: PolicyHandler) -> None:
        """An xApp registers the type it enforces; the stored instances are enforced at once."""
        with self._lock:
            self._types[policy_type.policy_type_id] = policy_type
            self._handlers[policy_type.policy_type_id] = handler
            self.enforce(policy_type.policy_type_id)

    def enforce(self, type_id: Optional[int] = None) -> None:
        """Hand the type's instances (or every type's) to its handler again, e.g. when the library changed."""
        with self._lock:
            for tid in [type_id] if type_id is not None else list(self._types):
                instances = self.store.list(tid)
                statuses = self._handlers[tid].enforce(instances)
                self._status = {k: v for k, v in self._status.items() if k[0] != tid}
                self._status.update({(tid, iid): s for iid, s in statuses.items()})

    # the A1 mediator's operations ---------------------------------------------------------
    def policy_type_ids(self) -> list[int]:
        return sorted(self._types)

    def policy_type(self, type_id: int) -> PolicyType:
        try:
            return self._types[type_id]
        except KeyError:
            raise NotFound(f"no policy type {type_id}; known: {', '.join(map(str, self.policy_type_ids()))}") from None

    def instance_ids(self, type_id: int) -> list[str]:
        self.policy_type(type_id)
        return [i.policy_instance_id for i in self.store.list(type_id)]

    def get(self, type_id: int, instance_id: str) -> dict:
        return self._instance(type_id, instance_id).body

    def put(self, type_id: int, instance_id: str, body) -> tuple[dict, bool]:
        """Validate, store and enforce; returns the stored body (with defaults) and whether it is new."""
        policy_type = self.policy_type(type_id)
        _check_instance_id(instance_id)
        clean = policy_type.validate(body)
        with self._lock:
            _, created = self.store.put(type_id, instance_id, clean)
            self.enforce(type_id)
        return clean, created

    def delete(self, type_id: int, instance_id: str) -> None:
        self._instance(type_id, instance_id)
        with self._lock:
            self.store.delete(type_id, instance_id)
            self.enforce(type_id)

    def status(self, type_id: int, instance_id: str) -> dict:
        instance = self._instance(type_id, instance_id)
        s = self._status.get((type_id, instance_id), PolicyStatus(False, "OTHER_REASON", "not yet enforced"))
        return {
            "enforceStatus": "ENFORCED" if s.enforced else "NOT_ENFORCED",
            "enforceReason": s.reason,
            "detail": s.detail,
            "created_at": instance.created_at,
            "updated_at": instance.updated_at,
        }

    def _instance(self, type_id: int, instance_id: str) -> PolicyInstance:
        self.policy_type(type_id)
        _check_instance_id(instance_id)
        instance = self.store.get(type_id, instance_id)
        if instance is None:
            raise NotFound(f"no policy instance {instance_id!r} of type {type_id}")
        return instance


_INSTANCE_ID = TypeAdapter(EntityId)


def _check_instance_id(instance_id: str) -> None:
    try:
        _INSTANCE_ID.validate_python(instance_id)
    except ValidationError:
        raise Invalid(
            f"policy instance id {instance_id!r} must be 1-128 letters, digits or ._~- "
            "(starting with a letter or digit)"
        ) from None
