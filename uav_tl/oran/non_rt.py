"""The Non-RT RIC (docs/method.md §6): the TL and CL rApps as jobs, each run in a worker process.

Jobs live in SQLite (:class:`~uav_tl.oran.jobs.JobStore`). Worker threads claim queued jobs one at
a time and run each in ``python -m uav_tl.oran worker JOB_ID`` (a child process, so a crash or a
cancel cannot take the RICs down); the child's output becomes the job's log, its result file the
job's result. At start-up, jobs that were running when the service died are retried (or failed
with the reason once out of attempts); queued ones simply run. A child exits by itself when its
parent dies, so a killed service leaves no orphan training on.
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Callable, Optional

from uav_tl.agent import NetworkMismatch
from uav_tl.atomic import atomic_write
from uav_tl.cities import CityError
from uav_tl.cities.catalog import CityConfig, build_city, builtin_names
from uav_tl.continual.fedavg import AggregationError
from uav_tl.library import LibraryError, LibraryMissing
from uav_tl.library.store import ReadOnlyLibrary
from uav_tl.oran import rapps
from uav_tl.oran.errors import Conflict, Invalid, NotFound, ORANError
from uav_tl.oran.jobs import Job, JobStore
from uav_tl.oran.rapps import cl_config, tl_config
from uav_tl.oran.schemas import CityFeaturesIn, CLJobRequest, DecisionRequest, TLJobRequest
from uav_tl.training import CheckpointError
from uav_tl.transfer.config import strategy_for

log = logging.getLogger("uav_tl.oran.non_rt")
RESULT_FILE = "result.json"


def _builtin_city(city: str) -> None:
    names = builtin_names()
    if city not in names:
        raise Invalid(f"city {city!r} is not a built-in city (jobs train in one); known: {', '.join(names)}")


def decision_summary(decision: dict) -> dict:
    """What a TL job keeps of the Near-RT RIC's decision (and the transfer history records)."""
    model = decision["model"]
    chosen = next((s["score"] for s in decision["scores"] if model and s["id"] == model["id"]), None)
    if chosen is None and decision["outcome"] == "selected":
        chosen = decision["best_score"]
    return {
        "decision_id": decision["decision_id"],
        "outcome": decision["outcome"],
        "similarity": chosen if decision["outcome"] in ("selected", "best_match") else None,
        "best_score": decision["best_score"],
        "tau": decision["tau"],
        "fallback": decision["fallback"],
        "weights": decision["weights"],
        "weights_mode": decision["weights_mode"],
        "selectable": decision["selectable"],
        "policy_instance_id": decision["policy_instance_id"],
        "scores": {s["city"]: s["score"] for s in decision["scores"]},
    }


class NonRTRIC:
    def __init__(
        self,
        store: JobStore,
        library,
        state_dir: Path,
        near_rt,
        max_attempts: int = 2,
        workers: int = 1,
        run_jobs: bool = True,
    ):
        self.store, self.library, self.near_rt = store, library, near_rt
        self.runs_dir = Path(state_dir) / "runs"
        self.state_dir = Path(state_dir)
        self.max_attempts, self.workers, self.run_jobs = max_attempts, workers, run_jobs
        self.on_job_done: list[Callable[[Job], None]] = []
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._procs: dict[str, subprocess.Popen] = {}
        self._cancelled: set[str] = set()
        self._lock = threading.Lock()

    # life cycle --------------------------------------------------------------------------------
    def start(self) -> list[Job]:
        """Recover what a previous run left behind, then start the workers; returns the recovered jobs."""
        self._salvage()
        recovered = self.store.recover()
        for job in recovered:
            log.warning(
                "job %s (%s) was %s: %s",
                job.id,
                job.kind,
                "queued again" if job.state == "queued" else "failed",
                job.error or "interrupted by a restart",
            )
        if self.run_jobs:
            for i in range(self.workers):
                t = threading.Thread(target=self._loop, name=f"oran-job-worker-{i}", daemon=True)
                t.start()
                self._threads.append(t)
        return recovered

    def close(self, timeout: float = 15.0) -> None:
        """Stop the workers; a running job's process is stopped and the job is left to the next start-up."""
        self._stop.set()
        self._wake.set()
        with self._lock:
            procs = list(self._procs.values())
        for p in procs:
            p.terminate()
        for t in self._threads:
            t.join(timeout)
        for p in procs:
            try:
                p.wait(timeout)
            except subprocess.TimeoutExpired:
                p.kill()
        self._threads.clear()

    def _salvage(self) -> None:
        """A job whose worker wrote its result but whose service died before recording it: done."""
        for job in self.store.list(state="running", limit=10_000):
            path = self.runs_dir / job.id / RESULT_FILE
            try:
                saved = json.loads(path.read_text())
            except (OSError, ValueError):
                continue
            if saved.get("attempt") == job.attempts:
                self.store.finish(job.id, job.attempts, saved["result"])

    # submitting ----------------------------------------------------------------------------------
    def _writable(self, what: str) -> None:
        """Conflict (409, one line) when the library refuses writes: a job that would store what it
        trains is refused before it is queued, not failed after its training."""
        if self.library is not None:
            try:
                self.library.check_writable(what)
            except ReadOnlyLibrary as err:
                raise Conflict(str(err)) from None

    def submit_tl(self, req: TLJobRequest) -> Job:
        _builtin_city(req.city)
        self._writable("store the model a TL job trains")
        if req.source_id is not None:
            source = self.near_rt.dispatch.model(req.source_id)  # NotFound: 404
            # a given model is fine-tuned with the recipe of its kind: a generalist with its own
            # observation and network (+strategy=generalist), any other as one transfer
            strategy = strategy_for("generalist" if source["kind"] == "generalist" else "given")
            decision, source_id = {"forced_source_id": source["id"]}, source["id"]
        else:
            if req.decision_id is not None:
                d = self.near_rt.decision(req.decision_id)  # NotFound: 404
                if d["city"] != req.city:
                    raise Invalid(f"decision {req.decision_id} was made for {d['city']!r}, not {req.city!r}")
            else:
                features = build_city(CityConfig(name=req.city, source="builtin")).features()
                d = self.near_rt.decide(DecisionRequest(city=req.city, features=CityFeaturesIn.of(features)))
            decision = decision_summary(d)
            source_id = d["model"]["id"] if d["model"] else None
            # the selection xApp decided: its pick is model selection's (M_G or a best match included)
            role = "nothing" if not source_id else "generalist" if d["outcome"] == "generalist" else "most_similar"
            strategy = strategy_for(role)
        params = {
            "city": req.city,
            "source_id": source_id,
            "strategy": strategy,
            "decision": decision,
            "episodes": req.episodes,
            "max_wall_s": req.max_wall_s,
            "seed": req.seed,
            "overrides": dict(req.overrides),
        }
        tl_config(params)  # a bad override is refused now
        return self._submit("tl", params)

    def submit_cl(self, req: CLJobRequest) -> Job:
        _builtin_city(req.city)
        self._writable("store the M_G version a CL job makes")
        params = req.model_dump(mode="json")
        cl_config(params)
        if self.library is not None and self.library.fallback() is None:
            raise Conflict(
                "continual learning needs the fallback model M_G, and the library has none; "
                "train it with `python -m uav_tl.build_library`"
            )
        return self._submit("cl", params)

    def _submit(self, kind: str, params: dict) -> Job:
        job = self.store.submit(kind, params, max_attempts=self.max_attempts)
        log.info("job %s (%s) queued: %s", job.id, kind, params.get("city"))
        self._wake.set()
        return job

    # reading and cancelling ---------------------------------------------------------------------
    def job(self, job_id: str) -> Job:
        job = self.store.get(job_id)
        if job is None:
            raise NotFound(f"no job {job_id!r}")
        return job

    def jobs(self, state: Optional[str] = None, kind: Optional[str] = None, limit: int = 100) -> list[Job]:
        return self.store.list(state=state, kind=kind, limit=limit)

    def cancel(self, job_id: str) -> Job:
        job = self.job(job_id)
        if job.finished:
            raise Conflict(f"job {job_id} is already {job.state}")
        with self._lock:
            proc = self._procs.get(job_id)
            if proc is not None:
                self._cancelled.add(job_id)
        if proc is not None:
            proc.terminate()  # the worker thread records the failure once the process has gone
            deadline = time.monotonic() + 30
            while not self.job(job_id).finished and time.monotonic() < deadline:
                time.sleep(0.05)
        else:
            self.store.fail(job_id, None, "cancelled")
        return self.job(job_id)

    def wait(self, job_id: str, timeout: Optional[float] = None, poll_s: float = 0.2) -> Job:
        """The job once finished (done or failed), or as it is when ``timeout`` runs out."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            job = self.job(job_id)
            if job.finished or (deadline is not None and time.monotonic() >= deadline):
                return job
            time.sleep(poll_s)

    # the workers --------------------------------------------------------------------------------
    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                job = self.store.claim()
            except Exception:  # a locked or damaged job table: keep serving, try again
                log.exception("cannot claim a job")
                job = None
            if job is None:
                self._wake.wait(1.0)
                self._wake.clear()
                continue
            if job.damaged:  # its params cannot be read: it can never run
                log.warning("job %s failed: %s", job.id, job.error)
                self.store.fail(job.id, job.attempts, job.error)
                continue
            try:
                self._run(job)
            except Exception as err:
                log.exception("job %s: the worker failed", job.id)
                self.store.fail(job.id, job.attempts, f"the worker failed: {type(err).__name__}: {err}")

    def _run(self, job: Job) -> None:
        root = str(self.library.root) if self.library is not None else ""
        cmd = [
            sys.executable,
            "-m",
            "uav_tl.oran",
            "worker",
            job.id,
            "--attempt",
            str(job.attempts),
            "--state-dir",
            str(self.state_dir),
            "--library",
            root,
        ]
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        proc = subprocess.Popen(
            cmd,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            text=True,
            bufsize=1,
            errors="replace",
            env=env,
        )
        with self._lock:
            self._procs[job.id] = proc
        log.info("job %s (%s, attempt %d) running in process %d", job.id, job.kind, job.attempts, proc.pid)
        self.store.append_log(job.id, f"worker process {proc.pid}\n")
        last = ""
        try:
            for line in proc.stdout:
                self.store.append_log(job.id, line if line.endswith("\n") else line + "\n")
                if line.strip():
                    last = line.strip()
            rc = proc.wait()
        finally:
            with self._lock:
                self._procs.pop(job.id, None)
                cancelled = job.id in self._cancelled
                self._cancelled.discard(job.id)
        if cancelled:
            self.store.fail(job.id, job.attempts, "cancelled")
            return
        if self._stop.is_set() and rc != 0:
            log.warning("job %s interrupted by the shutdown; the next start-up retries it", job.id)
            return
        saved = None
        if rc == 0:
            try:
                saved = json.loads((self.runs_dir / job.id / RESULT_FILE).read_text())
            except (OSError, ValueError):
                saved = None
        if saved is not None and saved.get("attempt") == job.attempts:
            self.store.finish(job.id, job.attempts, saved["result"])
            log.info("job %s done", job.id)
            done = self.store.get(job.id)
            for hook in self.on_job_done:
                hook(done)
        else:
            reason = (
                last.removeprefix("uav-tl: ")
                if last.startswith("uav-tl:")
                else (f"worker exited with status {rc}" + (f": {last}" if last else ""))
            )
            if rc == 0:
                reason = "worker exited without a result"
            self.store.fail(job.id, job.attempts, reason)
            log.warning("job %s failed: %s", job.id, reason)


def worker_main(job_id: str, attempt: int, state_dir: str, library_root: str) -> int:
    """The worker process: run one job's rApp and write its result file (``python -m uav_tl.oran worker``)."""
    _exit_with_parent()
    store = JobStore(Path(state_dir) / "jobs.sqlite")
    job = store.get(job_id)
    if job is None or job.state != "running" or job.attempts != attempt:
        print(
            f"uav-tl: job {job_id} is not running attempt {attempt} "
            f"({'unknown job' if job is None else f'{job.state}, attempt {job.attempts}'})",
            flush=True,
        )
        return 3
    run_dir = Path(state_dir) / "runs" / job_id
    run_dir.mkdir(parents=True, exist_ok=True)

    def emit(text: str) -> None:
        print(text, flush=True)

    try:
        runner = {"tl": rapps.run_tl, "cl": rapps.run_cl}[job.kind]
        result = runner(job.params, library_root, run_dir, emit=emit)
    except Exception as err:  # the job fails with a one-line reason; the traceback stays in its log
        expected = _expected_errors()
        if not isinstance(err, expected):
            traceback.print_exc(file=sys.stdout)
        msg = str(err).strip().splitlines()[0] if str(err).strip() else ""
        print(
            f"uav-tl: {msg or type(err).__name__}"
            if isinstance(err, expected)
            else f"uav-tl: {type(err).__name__}: {msg}",
            flush=True,
        )
        return 1
    with atomic_write(run_dir / RESULT_FILE) as fh:
        fh.write(json.dumps({"attempt": attempt, "result": result}, default=str).encode())
    return 0


def _expected_errors() -> tuple:
    return (ORANError, LibraryError, LibraryMissing, AggregationError, CheckpointError, NetworkMismatch, CityError)


def _exit_with_parent(poll_s: float = 0.5) -> None:
    """Exit when the parent (the service) is gone, so a killed service leaves no orphan job running."""
    parent = os.getppid()

    def watch():
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent:
                os._exit(70)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()
