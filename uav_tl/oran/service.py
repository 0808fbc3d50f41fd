"""`ORAN`: both RICs in one process, and the in-process API.

    with ORAN(ORANConfig(library="/data/lib")) as ric:     # starts the Non-RT RIC's job worker
        d = ric.decide("ottawa", features)                  # Near-RT RIC: similarity + selection xApps
        ric.put_policy(30001, "strict", {"tau": 0.8})       # A1: the selection xApp enforces it
        job = ric.wait_job(ric.submit_tl(city="ottawa", decision_id=d["decision_id"])["id"])

The HTTP routes (:mod:`uav_tl.oran.app`) call these same methods; inputs are validated by the
same pydantic models either way, and errors are :class:`~uav_tl.oran.errors.ORANError` s.
"""

from __future__ import annotations

import base64
import binascii
import gc
import logging
import threading
from typing import Optional

import safetensors
import safetensors.torch

from uav_tl.cities.features import FEATURE_NAMES, CityFeatures
from uav_tl.library import LibraryError, ModelEntry, open_library
from uav_tl.library.store import ReadOnlyLibrary
from uav_tl.oran.a1 import MODEL_SELECTION, MODEL_SELECTION_TYPE_ID, A1Mediator, PolicyStore
from uav_tl.oran.config import ORANConfig
from uav_tl.oran.errors import Conflict, Invalid, NotFound
from uav_tl.oran.jobs import JobStore
from uav_tl.oran.near_rt import CandidateSource, DispatchedModel, LibraryCandidates, NearRTRIC, model_summary
from uav_tl.oran.non_rt import NonRTRIC
from uav_tl.oran.rapps import generalist_network
from uav_tl.oran.schemas import CLJobRequest, DecisionRequest, ModelUpload, TLJobRequest, parse

log = logging.getLogger("uav_tl.oran")
# uploads checked and stored at once: each is CPU work (base64, safetensors, the weight checks,
# hashing) that holds the GIL, so more of them at once only delay the decisions sharing it
UPLOADS_AT_ONCE = 1


class ORAN:
    """The Near-RT RIC, the Non-RT RIC and the A1 interface between them, over one model library."""

    def __init__(self, config: Optional[ORANConfig] = None, candidates: Optional[CandidateSource] = None):
        self.config = config = config or ORANConfig()
        config.validate()
        self.library = open_library(config.library)
        self.library.check()  # like the job and policy stores below: a damaged index stops the start
        self.state_dir = config.resolved_state_dir(self.library.root)
        self.state_dir.mkdir(parents=True, exist_ok=True)
        self.near_rt = NearRTRIC(
            candidates or LibraryCandidates(self.library, generalist_network=generalist_network()),
            self.library,
            budget_ms=config.decision_budget_ms,
            decision_log_size=config.decision_log_size,
        )
        self.a1 = A1Mediator(PolicyStore(self.state_dir / "a1.sqlite"))
        self.a1.register(MODEL_SELECTION, self.near_rt.selection)
        self.near_rt.candidates.subscribe(self._library_changed)  # after each re-read, off the decisions' path
        self.non_rt = NonRTRIC(
            JobStore(self.state_dir / "jobs.sqlite"),
            self.library,
            self.state_dir,
            self.near_rt,
            max_attempts=config.max_attempts,
            workers=config.job_workers,
            run_jobs=config.run_jobs,
        )
        self.non_rt.on_job_done.append(lambda job: self.refresh())
        self._started = False
        self._uploading = threading.Semaphore(UPLOADS_AT_ONCE)

    # life cycle ----------------------------------------------------------------------------------
    def start(self) -> "ORAN":
        """Recover the job table and start the job worker (when ``config.run_jobs``)."""
        if not self._started:
            self.non_rt.start()
            self.refresh()
            if self.config.freeze_gc:
                # a full collection walks every object alive (torch and torchrl make ~400 000):
                # 150-300 ms, far over the decision budget. Objects alive now are left out of it.
                gc.collect()
                gc.freeze()
            self._started = True
        return self

    def close(self) -> None:
        if self._started:
            self.non_rt.close()
            self.near_rt.candidates.close()
            self._started = False

    def __enter__(self) -> "ORAN":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def refresh(self) -> None:
        """Re-read the library now and serve what it holds (the Near-RT RIC also notices changes by
        itself: the first decision after one has it re-read in the background)."""
        self.near_rt.candidates.refresh()

    def _library_changed(self) -> None:
        if any(i.body.get("weights") == "learned" for i in self.a1.store.list(MODEL_SELECTION_TYPE_ID)):
            self.a1.enforce(MODEL_SELECTION_TYPE_ID)  # learned weights are refitted on the new history

    def health(self) -> dict:
        stats = self.near_rt.clock.stats()
        return {
            "status": "ok",
            "library": str(self.library.root),
            "models": len(self.library),
            "jobs": self.non_rt.store.counts(),
            "policy": self.policy(),
            "decisions": stats["decisions"],
            "breaches": stats["breaches"],
        }

    # Near-RT RIC ---------------------------------------------------------------------------------
    def decide(self, city=None, features=None, top_k: int = 10, *, request: Optional[DecisionRequest] = None) -> dict:
        """The selection decision for a UAV entering ``city`` with ``features`` (CityFeatures or dict)."""
        if request is None:
            if isinstance(features, CityFeatures):
                features = {k: getattr(features, k) for k in FEATURE_NAMES}
            request = parse(DecisionRequest, {"city": city, "features": features, "top_k": top_k})
        return self.near_rt.decide(request)

    def decision(self, decision_id: str) -> dict:
        return self.near_rt.decision(decision_id)

    def dispatch(self, decision_id: str) -> DispatchedModel:
        """The decided model's stored weights and metadata (what the UAV receives)."""
        return self.near_rt.dispatch_decision(decision_id)

    def model(self, model_id: str) -> dict:
        return self.near_rt.dispatch.model(model_id)

    def model_weights(self, model_id: str) -> DispatchedModel:
        return self.near_rt.dispatch.weights(model_id)

    def models(self, kind: Optional[str] = None, city: Optional[str] = None) -> list[dict]:
        return [model_summary(e) for e in self.library.list(kind=kind, city=city)]

    def stats(self) -> dict:
        return self.near_rt.stats()

    def policy(self) -> dict:
        """The model-selection policy the Near-RT RIC enforces now."""
        return self.near_rt.selection.policy.describe()

    # A1 ------------------------------------------------------------------------------------------
    def policy_types(self) -> list[int]:
        return self.a1.policy_type_ids()

    def policy_type(self, type_id: int) -> dict:
        return self.a1.policy_type(type_id).describe()

    def policies(self, type_id: int) -> list[str]:
        return self.a1.instance_ids(type_id)

    def get_policy(self, type_id: int, instance_id: str) -> dict:
        return self.a1.get(type_id, instance_id)

    def put_policy(self, type_id: int, instance_id: str, body: dict) -> dict:
        """Create or replace a policy instance; returns its status once the xApp has applied it."""
        self.a1.put(type_id, instance_id, body)
        return self.a1.status(type_id, instance_id)

    def delete_policy(self, type_id: int, instance_id: str) -> None:
        self.a1.delete(type_id, instance_id)

    def policy_status(self, type_id: int, instance_id: str) -> dict:
        return self.a1.status(type_id, instance_id)

    # Non-RT RIC ----------------------------------------------------------------------------------
    def submit_tl(self, request: Optional[TLJobRequest] = None, **fields) -> dict:
        return self.non_rt.submit_tl(parse(TLJobRequest, request if request is not None else fields)).as_dict()

    def submit_cl(self, request: Optional[CLJobRequest] = None, **fields) -> dict:
        return self.non_rt.submit_cl(parse(CLJobRequest, request if request is not None else fields)).as_dict()

    def job(self, job_id: str) -> dict:
        return self.non_rt.job(job_id).as_dict()

    def jobs(self, state: Optional[str] = None, kind: Optional[str] = None, limit: int = 100) -> list[dict]:
        return [j.as_dict(with_log=False) for j in self.non_rt.jobs(state, kind, limit)]

    def cancel_job(self, job_id: str) -> dict:
        return self.non_rt.cancel(job_id).as_dict()

    def wait_job(self, job_id: str, timeout: Optional[float] = None) -> dict:
        return self.non_rt.wait(job_id, timeout).as_dict()

    def add_model(self, upload: Optional[ModelUpload] = None, **fields) -> dict:
        """Add an uploaded model to the library (weights: safetensors, checked against ``network``)."""
        upload = parse(ModelUpload, upload if upload is not None else fields)
        with self._uploading:  # one upload's CPU work at a time (UPLOADS_AT_ONCE)
            entry = self._store(upload)
        self.refresh()  # served once this returns (uploads that ask together share one re-read)
        log.info("model %s (%s %s v%d) uploaded", entry.id, entry.kind, entry.city, entry.version)
        return model_summary(entry)

    def _store(self, upload: ModelUpload) -> ModelEntry:
        tensors = _upload_tensors(upload)
        if upload.parent_id is not None:
            try:
                self.library.get(upload.parent_id)
            except LibraryError as err:
                raise NotFound(f"parent_id: {err}") from None
        try:  # the library checks the weights against the network, and the claimed metrics
            entry = self.library.add(
                ModelEntry(
                    city=upload.city,
                    kind=upload.kind,
                    features=upload.features.to_features().as_dict(),
                    network=upload.network.model_dump(exclude_none=True),
                    seed=upload.seed,
                    strategy=upload.strategy,
                    parent_id=upload.parent_id,
                    t_adapt_episodes=upload.t_adapt_episodes,
                    final_success=upload.final_success,
                    final_regret=upload.final_regret,
                    extra={"uploaded": True, **({"train_cities": upload.train_cities} if upload.train_cities else {})},
                ),
                tensors,
            )
        except ReadOnlyLibrary as err:
            raise Conflict(str(err)) from None
        except LibraryError as err:
            raise Invalid(str(err)) from None
        return entry


def _upload_tensors(upload: ModelUpload) -> dict:
    """The upload's weights as tensors (the library checks them against ``network``, their dtypes and
    values as the network's float32 included: :func:`uav_tl.library.store.check_weights`)."""
    try:
        data = base64.b64decode(upload.weights_safetensors_b64, validate=True)
    except (binascii.Error, ValueError):
        raise Invalid("weights_safetensors_b64 is not valid base64") from None
    try:
        tensors = safetensors.torch.load(data)
    except (safetensors.SafetensorError, ValueError, RuntimeError, OverflowError) as err:
        raise Invalid(f"weights_safetensors_b64 is not a safetensors file: {str(err)[:200]}") from None
    return tensors
