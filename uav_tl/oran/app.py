"""The HTTP service: FastAPI routes over :class:`~uav_tl.oran.service.ORAN` (the same methods as in process).

Paths:
* ``/a1-p/...``: the A1 policy interface, after the O-RAN SC A1 mediator (healthcheck, policy
  types, policy instances with PUT / GET / DELETE, their status);
* ``/near-rt/...``: selection decisions, dispatch of model weights, models, decision statistics;
* ``/non-rt/...``: TL and CL jobs, library uploads;
* ``/health``, ``/openapi.json``, ``/docs``.

Security: writes (A1 policies, jobs, library uploads) need ``Authorization: Bearer <token>``
(401 without it, 403 with a wrong one, 403 when the service has no token at all). Bodies are
size-limited (413), input is validated (422 with a one-line ``detail``). A model's damaged weight
file is a 409, a missing one (or a library that cannot be read) a 503, each with its reason.
"""

from __future__ import annotations

import contextlib
import json
import logging
import secrets
import socket
import threading
import time
from typing import Any, Optional

from fastapi import Body, Depends, FastAPI, HTTPException, Path, Query, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from pydantic import BaseModel
from starlette.exceptions import HTTPException as StarletteHTTPException

import uav_tl
from uav_tl.library import LibraryError
from uav_tl.oran.a1 import POLICY_TYPE_ID_MAX
from uav_tl.oran.config import ORANConfig
from uav_tl.oran.errors import ORANError
from uav_tl.oran.schemas import (
    CLJobRequest,
    DecisionOut,
    DecisionRequest,
    HealthOut,
    JobOut,
    ModelOut,
    ModelSelectionPolicy,
    ModelUpload,
    PolicyInEffect,
    PolicyStatusOut,
    PolicyTypeOut,
    StatsOut,
    TLJobRequest,
    describe_errors,
)
from uav_tl.oran.service import ORAN

log = logging.getLogger("uav_tl.oran.app")
ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.~-]{0,127}$"
UPLOAD_PATH = "/non-rt/library/models"


class ErrorOut(BaseModel):
    detail: str
    errors: Optional[list[dict[str, Any]]] = None


_DESCRIPTIONS = {
    401: "the write token is missing",
    403: "the write token is wrong, or writes are disabled",
    404: "not found",
    409: "not possible in the current state",
    413: "the request body is too large",
    422: "invalid input",
    503: "the model library or a model's weight file cannot be read now",
}


def _errors(*codes: int) -> dict:
    return {c: {"model": ErrorOut, "description": _DESCRIPTIONS[c]} for c in codes}


BINARY = {
    "content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}},
    "description": "the model's safetensors file; metadata in the X-Model-* headers",
}


class BodyLimit:
    """ASGI middleware: refuse a request body over the limit with 413, before the app reads it."""

    def __init__(self, app, limit: int, upload_limit: int, upload_paths: tuple[str, ...] = (UPLOAD_PATH,)):
        self.app, self.limit, self.upload_limit, self.upload_paths = app, limit, upload_limit, upload_paths

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        limit = self.upload_limit if scope["path"] in self.upload_paths else self.limit
        length = dict(scope["headers"]).get(b"content-length")
        if length is not None:
            try:
                n = int(length)
            except ValueError:
                return await _reject(send, 400, "the Content-Length header is not a number")
            if n > limit:
                return await _reject(send, 413, f"the request body ({n} bytes) is over the limit of {limit} bytes")
        messages, total = [], 0
        while True:
            message = await receive()
            messages.append(message)
            if message["type"] != "http.request":
                break
            total += len(message.get("body", b""))
            if total > limit:
                return await _reject(send, 413, f"the request body is over the limit of {limit} bytes")
            if not message.get("more_body", False):
                break

        async def replay():
            return messages.pop(0) if messages else await receive()

        return await self.app(scope, replay, send)


async def _reject(send, status: int, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())],
        }
    )
    await send({"type": "http.response.body", "body": body})


def create_app(oran=None, config: Optional[ORANConfig] = None) -> FastAPI:
    """The FastAPI app over ``oran`` (an :class:`~uav_tl.oran.service.ORAN`), or over one made from
    ``config`` that the app starts and closes with its lifespan."""
    owned = oran is None
    if owned:
        oran = ORAN(config or ORANConfig())
    token = oran.config.resolved_token()

    @contextlib.asynccontextmanager
    async def lifespan(app):
        oran.start()
        try:
            yield
        finally:
            if owned:
                oran.close()

    app = FastAPI(
        title="uav-tl O-RAN RICs",
        version=uav_tl.__version__,
        lifespan=lifespan,
        description=(
            "The paper's O-RAN placement (docs/method.md §6) as a service: a Near-RT RIC (city-similarity and "
            "model-selection xApps, dispatch of models to UAVs), a Non-RT RIC (transfer learning and continual "
            "learning rApps run as jobs) and an A1-style policy interface after the O-RAN SC A1 mediator."
        ),
    )
    app.state.oran = oran
    app.add_middleware(BodyLimit, limit=oran.config.max_body_bytes, upload_limit=oran.config.max_upload_bytes)
    bearer = HTTPBearer(auto_error=False, description="the service's write token")

    def require_token(creds: Optional[HTTPAuthorizationCredentials] = Depends(bearer)) -> None:
        if token is None:
            raise HTTPException(
                403,
                "write endpoints are disabled: the service was started without a token (--token or $UAV_TL_ORAN_TOKEN)",
            )
        if creds is None:
            raise HTTPException(
                401,
                "this endpoint needs the service's token: send 'Authorization: Bearer <token>'",
                headers={"WWW-Authenticate": "Bearer"},
            )
        if not secrets.compare_digest(creds.credentials.encode(), token.encode()):
            raise HTTPException(403, "the token is not valid")

    write = [Depends(require_token)]

    @app.exception_handler(ORANError)
    async def oran_error(request: Request, err: ORANError):
        return JSONResponse({"detail": str(err)}, status_code=err.status)

    @app.exception_handler(LibraryError)
    async def library_error(request: Request, err: LibraryError):  # what the RICs did not map: the index
        return JSONResponse({"detail": str(err)}, status_code=503)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, err: StarletteHTTPException):
        if err.status_code == 400 and err.detail == "There was an error parsing the body":  # FastAPI's, for non-UTF-8
            return JSONResponse({"detail": "invalid request: the body is not JSON text"}, status_code=422)
        return await http_exception_handler(request, err)

    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, err: RequestValidationError):
        errors = [
            {
                "loc": [str(p) for p in e.get("loc", ())],
                "msg": str(e.get("msg", "")).removeprefix("Value error, "),
                "type": str(e.get("type", "")),
            }
            for e in err.errors()
        ]
        return JSONResponse(
            {"detail": f"invalid request: {describe_errors(errors)}", "errors": errors}, status_code=422
        )

    # a fresh Path() per parameter: FastAPI keeps the parameter's name in it
    def type_id():
        return Path(ge=1, le=POLICY_TYPE_ID_MAX, description="policy type id (an integer, as in the A1 mediator)")

    def instance_id():
        return Path(pattern=ID_PATTERN, description="policy instance id (1-128 letters, digits, ._~-)")

    def some_id():
        return Path(pattern=ID_PATTERN)

    # A1 ------------------------------------------------------------------------------------------
    @app.get("/a1-p/healthcheck", tags=["A1"], summary="A1 is healthy when this answers 200")
    def a1_health() -> dict[str, str]:
        return {"status": "ok"}

    @app.get("/a1-p/policytypes", tags=["A1"], summary="Registered policy type ids")
    def policy_types() -> list[int]:
        return oran.policy_types()

    @app.get(
        "/a1-p/policytypes/{policy_type_id}",
        tags=["A1"],
        response_model=PolicyTypeOut,
        responses=_errors(404, 422),
        summary="A policy type: name, description, create_schema",
    )
    def policy_type(policy_type_id: int = type_id()):
        return oran.policy_type(policy_type_id)

    @app.get(
        "/a1-p/policytypes/{policy_type_id}/policies",
        tags=["A1"],
        responses=_errors(404, 422),
        summary="Instance ids of a policy type",
    )
    def policies(policy_type_id: int = type_id()) -> list[str]:
        return oran.policies(policy_type_id)

    @app.get(
        "/a1-p/policytypes/{policy_type_id}/policies/{policy_instance_id}",
        tags=["A1"],
        response_model=ModelSelectionPolicy,
        responses=_errors(404, 422),
        summary="A policy instance",
    )
    def get_policy(policy_type_id: int = type_id(), policy_instance_id: str = instance_id()):
        return oran.get_policy(policy_type_id, policy_instance_id)

    @app.put(
        "/a1-p/policytypes/{policy_type_id}/policies/{policy_instance_id}",
        tags=["A1"],
        status_code=202,
        dependencies=write,
        response_model=PolicyStatusOut,
        responses=_errors(401, 403, 404, 413, 422),
        summary="Create or replace a policy instance (the body follows the type's create_schema)",
    )
    def put_policy(
        body: ModelSelectionPolicy, policy_type_id: int = type_id(), policy_instance_id: str = instance_id()
    ):
        return oran.put_policy(policy_type_id, policy_instance_id, body.model_dump(mode="json"))

    @app.delete(
        "/a1-p/policytypes/{policy_type_id}/policies/{policy_instance_id}",
        tags=["A1"],
        status_code=202,
        dependencies=write,
        response_class=Response,
        responses={**_errors(401, 403, 404, 422), 202: {"description": "deleted"}},
        summary="Delete a policy instance",
    )
    def delete_policy(policy_type_id: int = type_id(), policy_instance_id: str = instance_id()):
        oran.delete_policy(policy_type_id, policy_instance_id)
        return Response(status_code=202)

    @app.get(
        "/a1-p/policytypes/{policy_type_id}/policies/{policy_instance_id}/status",
        tags=["A1"],
        response_model=PolicyStatusOut,
        responses=_errors(404, 422),
        summary="ENFORCED or NOT_ENFORCED",
    )
    def policy_status(policy_type_id: int = type_id(), policy_instance_id: str = instance_id()):
        return oran.policy_status(policy_type_id, policy_instance_id)

    # Near-RT RIC ---------------------------------------------------------------------------------
    @app.post(
        "/near-rt/decisions",
        tags=["Near-RT RIC"],
        response_model=DecisionOut,
        responses=_errors(409, 413, 422),
        summary="A UAV reports its new city's features; the selection xApp decides its model",
    )
    async def decide(request: DecisionRequest):
        return oran.decide(request=request)

    @app.get(
        "/near-rt/decisions/{decision_id}",
        tags=["Near-RT RIC"],
        response_model=DecisionOut,
        responses=_errors(404, 422),
        summary="A recent decision",
    )
    def decision(decision_id: str = some_id()):
        return oran.decision(decision_id)

    def _binary(d) -> Response:
        m = d.model
        return Response(
            d.data,
            media_type="application/octet-stream",
            headers={
                "X-Model-Id": m["id"],
                "X-Model-City": m["city"],
                "X-Model-Kind": m["kind"],
                "X-Model-Version": str(m["version"]),
                "X-Model-Sha256": d.sha256,
                "X-Model-Network": json.dumps(m.get("network") or {}),
                "X-Dispatch-Latency-Ms": f"{d.latency_ms:.3f}",
            },
        )

    @app.get(
        "/near-rt/decisions/{decision_id}/model",
        tags=["Near-RT RIC"],
        response_class=Response,
        responses={200: BINARY, **_errors(404, 409, 422, 503)},
        summary="Dispatch: the decided model's weights",
    )
    def dispatch(decision_id: str = some_id()):
        return _binary(oran.dispatch(decision_id))

    @app.get(
        "/near-rt/models",
        tags=["Near-RT RIC"],
        response_model=list[ModelOut],
        responses=_errors(422),
        summary="Library entries, oldest first",
    )
    def models(
        kind: Optional[str] = Query(None, pattern="^(city|fallback|generalist)$"),
        city: Optional[str] = Query(None, max_length=64),
    ):
        return oran.models(kind=kind, city=city)

    @app.get(
        "/near-rt/models/{model_id}",
        tags=["Near-RT RIC"],
        response_model=ModelOut,
        responses=_errors(404, 422),
        summary="A library entry's metadata",
    )
    def model(model_id: str = some_id()):
        return oran.model(model_id)

    @app.get(
        "/near-rt/models/{model_id}/weights",
        tags=["Near-RT RIC"],
        response_class=Response,
        responses={200: BINARY, **_errors(404, 409, 422, 503)},
        summary="Dispatch: a model's weights",
    )
    def model_weights(model_id: str = some_id()):
        return _binary(oran.model_weights(model_id))

    @app.get(
        "/near-rt/stats",
        tags=["Near-RT RIC"],
        response_model=StatsOut,
        summary="Decision latencies against the budget, breaches",
    )
    async def stats():
        return oran.stats()

    @app.get(
        "/near-rt/policy",
        tags=["Near-RT RIC"],
        response_model=PolicyInEffect,
        summary="The model-selection policy in effect",
    )
    async def policy():
        return oran.policy()

    # Non-RT RIC ----------------------------------------------------------------------------------
    @app.post(
        "/non-rt/jobs/tl",
        tags=["Non-RT RIC"],
        status_code=202,
        dependencies=write,
        response_model=JobOut,
        responses=_errors(401, 403, 404, 409, 413, 422),
        summary="TL rApp: fine-tune a model for a city",
    )
    def submit_tl(request: TLJobRequest):
        return oran.submit_tl(request)

    @app.post(
        "/non-rt/jobs/cl",
        tags=["Non-RT RIC"],
        status_code=202,
        dependencies=write,
        response_model=JobOut,
        responses=_errors(401, 403, 409, 413, 422),
        summary="CL rApp: fold a city's model into M_G",
    )
    def submit_cl(request: CLJobRequest):
        return oran.submit_cl(request)

    @app.get(
        "/non-rt/jobs",
        tags=["Non-RT RIC"],
        response_model=list[JobOut],
        responses=_errors(422),
        summary="Jobs, newest first (without logs)",
    )
    def jobs(
        state: Optional[str] = Query(None, pattern="^(queued|running|done|failed)$"),
        kind: Optional[str] = Query(None, pattern="^(tl|cl)$"),
        limit: int = Query(100, ge=1, le=1000),
    ):
        return oran.jobs(state=state, kind=kind, limit=limit)

    @app.get(
        "/non-rt/jobs/{job_id}",
        tags=["Non-RT RIC"],
        response_model=JobOut,
        responses=_errors(404, 422),
        summary="A job, with its log",
    )
    def job(job_id: str = some_id()):
        return oran.job(job_id)

    @app.delete(
        "/non-rt/jobs/{job_id}",
        tags=["Non-RT RIC"],
        dependencies=write,
        response_model=JobOut,
        responses=_errors(401, 403, 404, 409, 422),
        summary="Cancel a queued or running job",
    )
    def cancel_job(job_id: str = some_id()):
        return oran.cancel_job(job_id)

    @app.post(
        UPLOAD_PATH,
        tags=["Non-RT RIC"],
        status_code=201,
        dependencies=write,
        response_model=ModelOut,
        responses=_errors(401, 403, 404, 409, 413, 422),
        summary="Add a model trained elsewhere to the library",
    )
    def upload(request: ModelUpload = Body(...)):
        return oran.add_model(request)

    @app.get("/health", tags=["Service"], response_model=HealthOut, summary="Library, jobs, policy, decisions")
    def health():
        return oran.health()

    return app


# a real server on loopback, for tests, benchmarks and the deploy command ----------------------------
def free_socket(host: str = "127.0.0.1") -> socket.socket:
    """A listening-ready TCP socket bound to a free port of ``host``."""
    sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind((host, 0))
    return sock


class BackgroundServer:
    """``with BackgroundServer(app) as url:`` runs uvicorn in a thread on a free loopback port."""

    def __init__(self, app, host: str = "127.0.0.1", log_level: str = "warning"):
        import uvicorn

        self.sock = free_socket(host)
        port = self.sock.getsockname()[1]
        self.url = f"http://{host}:{port}"
        self.server = uvicorn.Server(uvicorn.Config(app, log_level=log_level, access_log=False, lifespan="on"))
        self.thread = threading.Thread(
            target=self.server.run, kwargs={"sockets": [self.sock]}, daemon=True, name="oran-uvicorn"
        )

    def __enter__(self) -> str:
        self.thread.start()
        deadline = time.monotonic() + 30
        while not self.server.started:
            if not self.thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError("uvicorn did not start")
            time.sleep(0.01)
        return self.url

    def __exit__(self, *exc) -> None:
        self.server.should_exit = True
        self.thread.join(30)
        self.sock.close()
