"""`RICClient`: the service over HTTP (httpx), with the method names of the in-process :class:`ORAN`."""

from __future__ import annotations

import json
import time
from typing import Optional

import httpx

from uav_tl.oran.errors import Conflict, Invalid, NotFound, ORANError
from uav_tl.oran.near_rt import DispatchedModel

_BY_STATUS = {404: NotFound, 409: Conflict, 422: Invalid}


class RICClient:
    def __init__(self, url: str, token: Optional[str] = None, timeout: float = 30.0):
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.url = url.rstrip("/")
        self.http = httpx.Client(base_url=self.url, headers=headers, timeout=timeout)

    def close(self) -> None:
        self.http.close()

    def __enter__(self) -> "RICClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _call(self, method: str, path: str, **kw) -> httpx.Response:
        try:
            r = self.http.request(method, path, **kw)
        except httpx.HTTPError as err:
            raise ORANError(f"cannot reach the RICs at {self.url}: {err}") from None
        if r.status_code >= 400:
            try:
                detail = r.json().get("detail", r.text)
            except ValueError:
                detail = r.text
            err = _BY_STATUS.get(r.status_code, ORANError)(f"{detail} (HTTP {r.status_code})")
            err.status = r.status_code
            raise err
        return r

    def _json(self, method: str, path: str, **kw):
        return self._call(method, path, **kw).json()

    # the subset of ORAN's API the deploy scenario and notebooks use --------------------------------
    def health(self) -> dict:
        return self._json("GET", "/health")

    def decide(self, city: str, features, top_k: int = 10) -> dict:
        if hasattr(features, "as_dict"):
            features = features.as_dict()
        return self._json("POST", "/near-rt/decisions", json={"city": city, "features": features, "top_k": top_k})

    def decision(self, decision_id: str) -> dict:
        return self._json("GET", f"/near-rt/decisions/{decision_id}")

    def _binary(self, path: str) -> DispatchedModel:
        t0 = time.perf_counter()
        r = self._call("GET", path)
        h = r.headers
        model = {
            "id": h["x-model-id"],
            "city": h["x-model-city"],
            "kind": h["x-model-kind"],
            "version": int(h["x-model-version"]),
            "weights_sha256": h["x-model-sha256"],
            "network": json.loads(h.get("x-model-network") or "{}"),
        }
        return DispatchedModel(model, r.content, h["x-model-sha256"], (time.perf_counter() - t0) * 1e3)

    def dispatch(self, decision_id: str) -> DispatchedModel:
        return self._binary(f"/near-rt/decisions/{decision_id}/model")

    def model_weights(self, model_id: str) -> DispatchedModel:
        return self._binary(f"/near-rt/models/{model_id}/weights")

    def model(self, model_id: str) -> dict:
        return self._json("GET", f"/near-rt/models/{model_id}")

    def models(self, kind: Optional[str] = None, city: Optional[str] = None) -> list[dict]:
        params = {k: v for k, v in (("kind", kind), ("city", city)) if v is not None}
        return self._json("GET", "/near-rt/models", params=params)

    def stats(self) -> dict:
        return self._json("GET", "/near-rt/stats")

    def policy(self) -> dict:
        return self._json("GET", "/near-rt/policy")

    def put_policy(self, type_id: int, instance_id: str, body: dict) -> dict:
        return self._json("PUT", f"/a1-p/policytypes/{type_id}/policies/{instance_id}", json=body)

    def get_policy(self, type_id: int, instance_id: str) -> dict:
        return self._json("GET", f"/a1-p/policytypes/{type_id}/policies/{instance_id}")

    def delete_policy(self, type_id: int, instance_id: str) -> None:
        self._call("DELETE", f"/a1-p/policytypes/{type_id}/policies/{instance_id}")

    def policy_status(self, type_id: int, instance_id: str) -> dict:
        return self._json("GET", f"/a1-p/policytypes/{type_id}/policies/{instance_id}/status")

    def submit_tl(self, **fields) -> dict:
        return self._json("POST", "/non-rt/jobs/tl", json=fields)

    def submit_cl(self, **fields) -> dict:
        return self._json("POST", "/non-rt/jobs/cl", json=fields)

    def job(self, job_id: str) -> dict:
        return self._json("GET", f"/non-rt/jobs/{job_id}")

    def jobs(self, state: Optional[str] = None, kind: Optional[str] = None, limit: int = 100) -> list[dict]:
        params = {k: v for k, v in (("state", state), ("kind", kind), ("limit", limit)) if v is not None}
        return self._json("GET", "/non-rt/jobs", params=params)

    def cancel_job(self, job_id: str) -> dict:
        return self._json("DELETE", f"/non-rt/jobs/{job_id}")

    def wait_job(self, job_id: str, timeout: Optional[float] = None, poll_s: float = 0.5) -> dict:
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            job = self.job(job_id)
            if job["state"] in ("done", "failed") or (deadline is not None and time.monotonic() >= deadline):
                return job
            time.sleep(poll_s)
