"""`ORANConfig`: where the RICs keep their state, the write token, the decision budget and limits."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

TOKEN_ENV = "UAV_TL_ORAN_TOKEN"
DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8710


@dataclass
class ORANConfig:
    library: Optional[str] = None  # the model library; None: $UAV_TL_LIBRARY or ~/.local/share/uav-tl/library
    state_dir: Optional[str] = None  # jobs.sqlite, a1.sqlite and job run folders; None: <library>/oran
    token: Optional[str] = None  # the write token; None: $UAV_TL_ORAN_TOKEN; none at all: writes refused
    decision_budget_ms: float = 10.0  # the Near-RT RIC loop's budget per selection decision
    max_body_bytes: int = 1 << 20  # any request body (JSON)
    max_upload_bytes: int = 64 << 20  # a library upload (JSON with base64 weights)
    run_jobs: bool = True  # run the Non-RT RIC's job worker (False: jobs only queue, e.g. for API tests)
    job_workers: int = 1  # jobs run at a time, each in its own process
    max_attempts: int = 2  # a job interrupted by a restart is retried until it was started this often
    decision_log_size: int = 10_000  # decisions kept for dispatch by decision id
    freeze_gc: bool = True  # at start: gc.freeze(), so a full collection over torch's objects cannot stall decisions

    def resolved_token(self) -> Optional[str]:
        token = self.token if self.token is not None else os.environ.get(TOKEN_ENV)
        return token or None

    def resolved_state_dir(self, library_root: Path) -> Path:
        return Path(self.state_dir).expanduser() if self.state_dir else library_root / "oran"

    def validate(self) -> None:
        if not self.decision_budget_ms > 0:
            raise ValueError(f"decision_budget_ms must be positive, got {self.decision_budget_ms}")
        if self.max_body_bytes < 1024 or self.max_upload_bytes < self.max_body_bytes:
            raise ValueError("max_body_bytes must be >= 1024 and max_upload_bytes >= max_body_bytes")
        if self.job_workers < 1 or self.max_attempts < 1:
            raise ValueError("job_workers and max_attempts must be >= 1")
        token = self.resolved_token()
        if token is not None and len(token) < 8:
            raise ValueError("the write token must have at least 8 characters")
