"""The Near-RT RIC (docs/method.md §6): the library's read side, the similarity and selection xApps, dispatch.

* :class:`LibraryCandidates` keeps what selection needs in memory: one model per library city
  (the library's best, :meth:`ModelStore.similarity_entries`) as an [n, 6] feature matrix, plus
  M_G. A decision only reads that snapshot: a thread of its own re-reads the library when the
  index changes (a ``stat`` of its SQLite files per decision, a few microseconds) or a writer of
  this process asks, and swaps the new snapshot in whole, so uploads and re-reads never hold a
  decision up. :class:`StaticCandidates` is the same from a given matrix (benchmarks with
  synthetic libraries).
* :class:`SimilarityXApp` scores the new city against the candidates (five factors, normalisers
  over every library city plus the new one) and :class:`SelectionXApp` applies the A1 policy in
  effect: tau, weights, which models are selectable and the fallback rule. Together they make
  the same decision as the ``selection`` strategy (:func:`uav_tl.transfer.strategies.resolve_start`).
  Below tau the rule ``generalist`` serves the newest generalist that never trained in the city
  (M_G where there is none), for a TL job to fine-tune with the generalist's recipe.
* :class:`Dispatch` serves a model's stored safetensors bytes and metadata, checked by sha256
  (a damaged file is a 409, a missing one a 503).

Every decision is timed (``time.perf_counter``, from the validated request to the decision);
one over the budget (10 ms by default) is logged and counted.
"""

from __future__ import annotations

import collections
import hashlib
import logging
import os
import threading
import time
import uuid
from dataclasses import dataclass, field
from typing import Callable, Optional, Protocol

import numpy as np

from uav_tl.cities.features import FEATURE_NAMES
from uav_tl.library import BUILD_HINT, LibraryError, of_network
from uav_tl.library.store import DamagedWeights, MissingWeights
from uav_tl.oran.a1 import MODEL_SELECTION_TYPE_ID, PolicyInstance, PolicyStatus
from uav_tl.oran.errors import Conflict, NotFound, Unavailable
from uav_tl.oran.schemas import DecisionRequest
from uav_tl.transfer.learned import learned_weights
from uav_tl.transfer.similarity import FACTORS, Choice, SimilarityWeights, choose

log = logging.getLogger("uav_tl.oran.near_rt")


def model_summary(entry) -> dict:
    """A :class:`~uav_tl.library.ModelEntry`'s metadata as the API shows it (no curve, config or extra)."""
    return {
        "id": entry.id,
        "city": entry.city,
        "kind": entry.kind,
        "version": entry.version,
        "strategy": entry.strategy,
        "parent_id": entry.parent_id,
        "seed": entry.seed,
        "t_adapt_episodes": entry.t_adapt_episodes,
        "final_success": entry.final_success,
        "final_regret": entry.final_regret,
        "features": {k: float(v) for k, v in entry.features.items()},
        "network": entry.network,
        "created_at": entry.created_at,
        "weights_sha256": entry.weights_sha256,
    }


# the library's read side ------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Candidates:
    """A snapshot of the models selection chooses from: one per library city, as arrays."""

    models: list[dict]  # model summaries, one per city, in library order
    matrix: np.ndarray  # [n, 6] features (FEATURE_NAMES order)
    converged: np.ndarray  # [n] bool: met the convergence criterion in its own city
    fallback: Optional[dict] = None  # M_G's summary
    size: int = 0  # entries in the library (all kinds and versions)
    # the generalists a TL job can fine-tune (of the network +strategy=generalist builds), oldest
    # first: (summary, the cities each trained in)
    generalists: tuple = ()
    cities: list[str] = field(init=False)
    row_of_city: dict = field(init=False)
    _extremes: tuple = field(init=False)

    def __post_init__(self):
        m = np.ascontiguousarray(self.matrix, dtype=np.float64).reshape(-1, len(FEATURE_NAMES))
        conv = np.asarray(self.converged, dtype=bool).reshape(-1)
        if len(self.models) != len(m) or len(conv) != len(m):
            raise ValueError("models, matrix and converged must have one row per candidate")
        cities = [c["city"] for c in self.models]
        set_ = object.__setattr__
        set_(self, "matrix", m)
        set_(self, "converged", conv)
        set_(self, "cities", cities)
        set_(self, "row_of_city", {c: i for i, c in enumerate(cities)})
        set_(self, "_extremes", _two_extremes(m))

    def __len__(self) -> int:
        return len(self.models)

    def generalist_for(self, city: str) -> Optional[dict]:
        """The newest generalist that never trained in ``city`` (its summary), None if none."""
        return next((m for m, cities in reversed(self.generalists) if city not in cities), None)

    def feature_range(self, without: Optional[int] = None) -> Optional[tuple[np.ndarray, np.ndarray]]:
        """Per-column (min, max) over the candidates, leaving out row ``without``; None if none remain."""
        n = len(self.models) - (without is not None)
        if n <= 0:
            return None
        lo1, lo_at, lo2, hi1, hi_at, hi2 = self._extremes
        if without is None:
            return lo1, hi1
        return np.where(lo_at == without, lo2, lo1), np.where(hi_at == without, hi2, hi1)


def _two_extremes(m: np.ndarray) -> tuple:
    """Per column: the smallest value, its row, the second smallest; the same for the largest.
    Enough to know each column's range with any one row left out, in O(1)."""
    cols = m.shape[1]
    if len(m) == 0:
        z = np.zeros(cols)
        return z, np.full(cols, -1), z, z, np.full(cols, -1), z
    lo_at, hi_at = m.argmin(axis=0), m.argmax(axis=0)
    idx = np.arange(cols)
    lo1, hi1 = m[lo_at, idx], m[hi_at, idx]
    if len(m) == 1:
        return lo1, lo_at, lo1, hi1, hi_at, hi1
    masked = m.copy()
    masked[lo_at, idx] = np.inf
    lo2 = masked.min(axis=0)
    masked[lo_at, idx] = m[lo_at, idx]
    masked[hi_at, idx] = -np.inf
    hi2 = masked.max(axis=0)
    return lo1, lo_at, lo2, hi1, hi_at, hi2


class CandidateSource(Protocol):
    def snapshot(self) -> Candidates:
        """The candidates served now (never waits for a rebuild once there is a snapshot)."""

    def refresh(self) -> None:
        """Rebuild from the library as it is now; return once that snapshot is served."""

    def subscribe(self, callback: Callable[[], None]) -> None:
        """Call ``callback`` after every rebuild (in the rebuilding thread)."""

    def close(self) -> None:
        """Stop what rebuilds the candidates."""


@dataclass(frozen=True, eq=False)
class _Served:
    candidates: Candidates
    signature: tuple  # of the index files, taken before the library was read


class LibraryCandidates:
    """Candidates from a :class:`~uav_tl.library.SQLiteLibrary`, served from memory.

    A decision reads one attribute, the snapshot served now, and never waits for the library:
    the snapshot is rebuilt by a thread of its own (from one SQLite read transaction, so from one
    state of the library) and swapped in whole. A decision that sees the index changed (a ``stat``
    of its SQLite files, a few microseconds) asks for a rebuild and is served the current snapshot
    meanwhile; a writer of this process calls :meth:`refresh` after its commit and waits for the
    snapshot that holds its write (writers that ask together share one rebuild). A rebuild that
    fails leaves the last snapshot served; only the first one, or a :meth:`refresh`, raises.
    ``generalist_network``: the signature the generalists must have to be candidates of the
    ``generalist`` fallback rule (the network a TL job from a generalist builds; None: any)."""

    def __init__(self, library, generalist_network: Optional[dict] = None):
        self.library = library
        self.generalist_network = generalist_network
        self._files = (library.index_path, library.index_path.with_name(library.index_path.name + "-wal"))
        self._served: Optional[_Served] = None
        lock = threading.Lock()
        self._asks = threading.Condition(lock)  # the rebuilding thread waits here for an ask
        self._answers = threading.Condition(lock)  # callers of refresh() wait here for its snapshot
        self._asked = 0  # rebuilds asked for, numbered 1, 2, ...
        self._started = 0  # the newest ask a rebuild has started on
        self._built = 0  # the newest ask the served snapshot answers
        self._error: Optional[tuple[int, Exception]] = None  # the last rebuild's failure: (its ask, the error)
        self._failed: Optional[tuple] = None  # the index signature it failed on (not asked again for)
        self._thread: Optional[threading.Thread] = None
        self._closing = False
        self._callbacks: list[Callable[[], None]] = []
        self.refreshes = 0

    def _signature(self) -> tuple:
        out = []
        for path in self._files:
            try:
                st = os.stat(path)
                out.append((st.st_mtime_ns, st.st_size))
            except FileNotFoundError:
                out.append(None)
        return tuple(out)

    def snapshot(self) -> Candidates:
        served = self._served
        if served is None:
            self.refresh()
            return self._served.candidates
        sig = self._signature()
        if sig != served.signature and sig != self._failed:
            self._ask()
        return served.candidates

    def refresh(self) -> None:
        ticket = self._ask()
        with self._answers:
            self._answers.wait_for(lambda: self._built >= ticket or (self._error and self._error[0] >= ticket))
            if self._built < ticket:
                raise self._error[1]

    def subscribe(self, callback: Callable[[], None]) -> None:
        self._callbacks.append(callback)

    def close(self) -> None:
        """Stop the rebuilding thread (a later snapshot or refresh starts a new one)."""
        with self._asks:
            thread, self._thread, self._closing = self._thread, None, True
            self._asks.notify()
        if thread is not None:
            thread.join()
        with self._asks:
            self._closing = False

    def _ask(self) -> int:
        """Ask for a rebuild that starts after this call; its number (asks not yet started share one)."""
        with self._asks:
            if self._asked == self._started:
                self._asked += 1
                self._asks.notify()
            if self._thread is None:
                self._thread = threading.Thread(target=self._rebuild_forever, daemon=True, name="near-rt-candidates")
                self._thread.start()
            return self._asked

    def _rebuild_forever(self) -> None:
        while True:
            with self._asks:
                self._asks.wait_for(lambda: self._closing or self._asked > self._started)
                if self._closing:
                    return
                self._started = ticket = self._asked
            sig = self._signature()  # taken before reading: a write meanwhile asks for one more rebuild
            try:
                served = _Served(self._read(), sig)
            except Exception as err:  # noqa: BLE001 -- for the callers of refresh(); the last snapshot stays
                log.error("the Near-RT RIC cannot re-read the model library (it serves the last snapshot): %s", err)
                with self._answers:
                    self._error, self._failed = (ticket, err), sig
                    self._answers.notify_all()
                continue
            with self._answers:
                self._served, self._built, self._error, self._failed = served, ticket, None, None
                self.refreshes += 1
                self._answers.notify_all()
            for callback in self._callbacks:
                try:
                    callback()
                except Exception:  # noqa: BLE001 -- a hook must not stop the rebuilds
                    log.exception("a hook run after the model library was re-read failed")

    def _read(self) -> Candidates:
        """The candidates as the library holds them now (one read transaction)."""
        with self.library.read_snapshot():
            entries = self.library.similarity_entries()
            fallback = self.library.fallback()
            generalists = of_network(self.library.list(kind="generalist"), self.generalist_network)
            size = len(self.library)
        matrix = np.array([[e.features[k] for k in FEATURE_NAMES] for e in entries], dtype=np.float64)
        return Candidates(
            [model_summary(e) for e in entries],
            matrix.reshape(-1, len(FEATURE_NAMES)),
            np.array([e.converged for e in entries], dtype=bool),
            model_summary(fallback) if fallback else None,
            size=size,
            generalists=tuple((model_summary(g), tuple(g.extra.get("train_cities", []))) for g in generalists),
        )


class StaticCandidates:
    """Candidates from a given feature matrix (synthetic libraries for benchmarks and tests)."""

    def __init__(
        self, matrix: np.ndarray, cities: Optional[list[str]] = None, converged=None, fallback: Optional[dict] = None
    ):
        matrix = np.asarray(matrix, dtype=np.float64).reshape(-1, len(FEATURE_NAMES))
        cities = cities or [f"city{i}" for i in range(len(matrix))]
        models = [
            {
                "id": f"synthetic-{i}",
                "city": c,
                "kind": "city",
                "version": 1,
                "strategy": "synthetic",
                "features": dict(zip(FEATURE_NAMES, map(float, row))),
                "created_at": 0.0,
                "weights_sha256": "",
            }
            for i, (c, row) in enumerate(zip(cities, matrix))
        ]
        conv = np.ones(len(matrix), bool) if converged is None else converged
        self._snap = Candidates(models, matrix, conv, fallback, size=len(models) + (fallback is not None))
        self.refreshes = 1

    def snapshot(self) -> Candidates:
        return self._snap

    def refresh(self) -> None:
        pass

    def subscribe(self, callback: Callable[[], None]) -> None:
        pass

    def close(self) -> None:
        pass


# the A1 policy, resolved -------------------------------------------------------------------
@dataclass(frozen=True)
class SelectionPolicy:
    tau: float = 0.6
    weights: SimilarityWeights = SimilarityWeights()
    weights_mode: str = "hand"  # hand | learned
    fallback: str = "mg"  # mg | best_match | scratch | generalist
    selectable: str = "converged"  # converged | all
    instance_id: Optional[str] = None  # the A1 instance; None: the defaults
    detail: str = "no policy instance: the defaults (tau 0.6, equal weights, fallback M_G)"

    def describe(self) -> dict:
        return {
            "policy_type_id": MODEL_SELECTION_TYPE_ID,
            "policy_instance_id": self.instance_id,
            "tau": self.tau,
            "weights": dict(zip(FACTORS, map(float, self.weights.as_array()))),
            "weights_mode": self.weights_mode,
            "fallback": self.fallback,
            "selectable": self.selectable,
            "detail": self.detail,
        }


# xApps ---------------------------------------------------------------------------------------
class SimilarityXApp:
    """Scores a new city against the candidates with the selection strategy's own rule
    (:func:`uav_tl.transfer.similarity.choose`), the normalisers' span taken from the snapshot's
    cached extremes."""

    def choose(self, x: np.ndarray, cands: Candidates, policy: "SelectionPolicy", target_row: Optional[int]) -> Choice:
        return choose(
            x,
            cands.matrix,
            cands.converged,
            tau=policy.tau,
            weights=policy.weights,
            selectable=policy.selectable,
            exclude_row=target_row,
            feature_range=cands.feature_range(without=target_row),
        )


class SelectionXApp:
    """Enforces the model-selection policy and picks the model: M* = argmax S if S >= tau, else the
    fallback rule. Implements :class:`~uav_tl.oran.a1.PolicyHandler`."""

    def __init__(self, learned: Optional[Callable[[], SimilarityWeights]] = None):
        self.learned = learned  # fits weights on the library's history; None: no history here
        self.policy = SelectionPolicy()

    def resolve(self, instance: PolicyInstance) -> SelectionPolicy:
        """The instance as a policy; ValueError when it cannot be applied now."""
        body = instance.body
        if body["weights"] == "learned":
            if self.learned is None:
                raise ValueError("learned weights need a model library with a transfer history")
            weights, mode = self.learned(), "learned"
        else:
            weights, mode = SimilarityWeights(**body["weights"]), "hand"
        return SelectionPolicy(
            tau=float(body["tau"]),
            weights=weights,
            weights_mode=mode,
            fallback=body["fallback"],
            selectable=body["selectable"],
            instance_id=instance.policy_instance_id,
            detail=f"A1 policy instance {instance.policy_instance_id!r}",
        )

    def enforce(self, instances: list[PolicyInstance]) -> dict[str, PolicyStatus]:
        statuses: dict[str, PolicyStatus] = {}
        chosen: Optional[SelectionPolicy] = None
        for inst in sorted(instances, key=lambda i: -i.revision):  # newest first
            if chosen is not None:
                statuses[inst.policy_instance_id] = PolicyStatus(
                    False, "OTHER_REASON", f"superseded by the newer instance {chosen.instance_id!r}"
                )
                continue
            try:
                chosen = self.resolve(inst)
                statuses[inst.policy_instance_id] = PolicyStatus(True)
            except ValueError as err:
                statuses[inst.policy_instance_id] = PolicyStatus(False, "STATEMENT_NOT_APPLICABLE", str(err))
        if chosen is None and instances:
            chosen = SelectionPolicy(
                detail="no applicable policy instance: the defaults (tau 0.6, equal weights, fallback M_G)"
            )
        self.policy = chosen or SelectionPolicy()
        return statuses

    @property
    def uses_learned(self) -> bool:
        return self.policy.weights_mode == "learned"


# timing --------------------------------------------------------------------------------------
class DecisionClock:
    """Decision latencies against the budget: counts, breaches and a window of recent latencies."""

    def __init__(self, budget_ms: float, window: int = 10_000):
        self.budget_ms = float(budget_ms)
        self._recent: collections.deque = collections.deque(maxlen=window)
        self._lock = threading.Lock()
        self.decisions = 0
        self.breaches = 0

    def record(self, latency_ms: float, what: str) -> bool:
        within = latency_ms <= self.budget_ms
        with self._lock:
            self.decisions += 1
            self._recent.append(latency_ms)
            if not within:
                self.breaches += 1
        if not within:
            log.warning(
                "decision budget breached: %s took %.3f ms (budget %g ms; %d breach(es) so far)",
                what,
                latency_ms,
                self.budget_ms,
                self.breaches,
            )
        return within

    def stats(self) -> dict:
        with self._lock:
            recent = np.array(self._recent, dtype=np.float64)
            decisions, breaches = self.decisions, self.breaches
        pct = (lambda q: float(np.percentile(recent, q))) if len(recent) else (lambda q: None)
        return {
            "decisions": decisions,
            "breaches": breaches,
            "budget_ms": self.budget_ms,
            "p50_ms": pct(50),
            "p99_ms": pct(99),
            "max_ms": float(recent.max()) if len(recent) else None,
            "window": len(recent),
        }


# dispatch ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DispatchedModel:
    model: dict  # summary
    data: bytes  # the stored safetensors file
    sha256: str
    latency_ms: float


class Dispatch:
    """A model's weights as the library stores them (safetensors bytes, sha256-checked), cached."""

    def __init__(self, library, cache_size: int = 8):
        self.library = library
        self._cache: collections.OrderedDict[str, tuple[dict, bytes]] = collections.OrderedDict()
        self._cache_size = cache_size
        self._lock = threading.Lock()
        self.count = 0

    def model(self, model_id: str) -> dict:
        if self.library is None:
            raise NotFound(f"no model {model_id!r}: this Near-RT RIC has no model library")
        try:
            return model_summary(self.library.get(model_id))
        except LibraryError as err:
            if "no model" in str(err):
                raise NotFound(str(err)) from None
            raise

    def weights(self, model_id: str) -> DispatchedModel:
        t0 = time.perf_counter()
        with self._lock:
            hit = self._cache.get(model_id)
            if hit is not None:
                self._cache.move_to_end(model_id)
        if hit is None:
            summary = self.model(model_id)
            data = self._read(model_id, summary)
            with self._lock:
                self._cache[model_id] = (summary, data)
                while len(self._cache) > self._cache_size:
                    self._cache.popitem(last=False)
            hit = (summary, data)
        with self._lock:
            self.count += 1
        return DispatchedModel(hit[0], hit[1], hit[0]["weights_sha256"], (time.perf_counter() - t0) * 1e3)

    def _read(self, model_id: str, summary: dict) -> bytes:
        try:
            data = self.library.weights_bytes(model_id)  # sha256-checked by the library
        except DamagedWeights as err:
            raise Conflict(str(err)) from None
        except MissingWeights as err:
            raise Unavailable(str(err)) from None
        summary["weights_sha256"] = hashlib.sha256(data).hexdigest()
        return data


# the RIC -------------------------------------------------------------------------------------
class NearRTRIC:
    """The similarity and selection xApps over a candidate source, with decision timing and dispatch."""

    def __init__(
        self, candidates: CandidateSource, library=None, budget_ms: float = 10.0, decision_log_size: int = 10_000
    ):
        self.candidates = candidates
        self.library = library
        learned = None
        if library is not None:

            def learned():
                return learned_weights(library)

        self.similarity = SimilarityXApp()
        self.selection = SelectionXApp(learned)
        self.dispatch = Dispatch(library)
        self.clock = DecisionClock(budget_ms, window=10_000)
        self._decisions: collections.OrderedDict[str, dict] = collections.OrderedDict()
        self._log_size = decision_log_size
        self._lock = threading.Lock()

    def decide(self, req: DecisionRequest) -> dict:
        """The model for a UAV entering ``req.city``, under the policy in effect (timed)."""
        t0 = time.perf_counter()
        cands = self.candidates.snapshot()
        policy = self.selection.policy
        x = np.array([getattr(req.features, k) for k in FEATURE_NAMES], dtype=np.float64)
        target_row = cands.row_of_city.get(req.city)  # the city's own model is not a transfer source
        choice = self.similarity.choose(x, cands, policy, target_row)
        d, rows = choice.decision, choice.rows
        n = len(d.scores)
        best_row = choice.best_row
        if not d.fallback:
            model, outcome = cands.models[best_row], "selected"
        elif policy.fallback == "scratch":
            model, outcome = None, "scratch"
        elif policy.fallback == "best_match" and best_row is not None:
            model, outcome = cands.models[best_row], "best_match"
        elif policy.fallback == "generalist" and (held_out := cands.generalist_for(req.city)) is not None:
            model, outcome = held_out, "generalist"  # none that never saw the city: M_G, as below
        else:
            model, outcome = cands.fallback, "fallback"
            if model is None:
                raise Conflict(self._no_model_message(cands, d, policy))
        top = _top_k(d.scores, req.top_k)
        top_rows = rows[top].tolist()
        scores = [
            {"id": cands.models[r]["id"], "city": cands.models[r]["city"], "score": s, "factors": dict(zip(FACTORS, f))}
            for r, s, f in zip(top_rows, d.scores[top].tolist(), d.factors[top].tolist())
        ]
        decision = {
            "decision_id": uuid.uuid4().hex,
            "city": req.city,
            "created_at": time.time(),
            "model": model,
            "outcome": outcome,
            "fallback": bool(d.fallback),
            "best_score": None if n == 0 else float(d.score),
            "tau": float(d.tau),
            "weights": dict(zip(FACTORS, map(float, policy.weights.as_array()))),
            "weights_mode": policy.weights_mode,
            "fallback_rule": policy.fallback,
            "selectable": policy.selectable,
            "policy_type_id": MODEL_SELECTION_TYPE_ID,
            "policy_instance_id": policy.instance_id,
            "n_candidates": n,
            "scores": scores,
            "budget_ms": self.clock.budget_ms,
        }
        latency = (time.perf_counter() - t0) * 1e3
        decision["latency_ms"] = latency
        decision["within_budget"] = self.clock.record(latency, f"decision for {req.city!r} over {n} candidate(s)")
        with self._lock:
            self._decisions[decision["decision_id"]] = decision
            if len(self._decisions) > self._log_size:
                self._decisions.popitem(last=False)
        return decision

    def _no_model_message(self, cands: Candidates, d, policy: SelectionPolicy) -> str:
        if cands.size == 0:
            where = f" at {self.library.root}" if self.library is not None else ""
            return f"the model library{where} is empty; build it with `{BUILD_HINT}`"
        if len(d.scores) == 0:
            why = f"no {'converged ' if policy.selectable == 'converged' else ''}model of another city to select"
        else:
            why = f"best similarity {d.score:.3f} < tau {d.tau:g}"
        return f"{why}, so the policy falls back to M_G, and the library has no M_G; train it with `{BUILD_HINT}`"

    def decision(self, decision_id: str) -> dict:
        with self._lock:
            found = self._decisions.get(decision_id)
        if found is None:
            raise NotFound(f"no decision {decision_id!r} (the Near-RT RIC keeps the last {self._log_size})")
        return found

    def dispatch_decision(self, decision_id: str) -> DispatchedModel:
        decision = self.decision(decision_id)
        if decision["model"] is None:
            raise Conflict(f"decision {decision_id} chose no model (train from scratch): nothing to dispatch")
        return self.dispatch.weights(decision["model"]["id"])

    def stats(self) -> dict:
        cands = self.candidates.snapshot()
        return {
            **self.clock.stats(),
            "candidates": len(cands),
            "library_refreshes": getattr(self.candidates, "refreshes", 0),
            "dispatches": self.dispatch.count,
        }


def _top_k(scores: np.ndarray, k: int) -> np.ndarray:
    """Indices of the k best scores, best first (ties: lower index first)."""
    n = len(scores)
    if k <= 0 or n == 0:
        return np.empty(0, dtype=np.int64)
    if k < n:
        part = np.argpartition(-scores, k - 1)[:k]
        return part[np.lexsort((part, -scores[part]))]
    return np.lexsort((np.arange(n), -scores))
