"""The paper's protocol (docs/method.md §7.2) as a resumable sequence of stages of training runs.

For each experiment of the preset:

1. ``library``: every library city from scratch (registered as a city model) and M_G from
   scratch in its neutral city (registered as the fallback);
2. one stage per new city, in order: the selection and naive-transfer decisions are taken with
   the library as it stands (the same code as ``+strategy=selection`` / ``naive``), then scratch,
   transfer from each library model and from M_G run over the seeds. The runs from the model
   that selection picked register their models: the new city joins the library;
3. ``continual`` (optional): M_G folded with every new city but the last (the CL rApp's
   ``update_fallback``), each version fine-tuned on the last city over the seeds.

With ``generalist: true`` in an experiment, its library stage also trains one generalist per
library seed (``+strategy=scratch +experiment=generalist cities=[<library>]``: one map-aware policy
over all the library cities at once, registered as kind "generalist"), and each new city's stage
fine-tunes it over the seeds (``+strategy=generalist source_id=<its id>``; a new city is never a
library city, so it is held out): the report's "generalist" row.

Selection and naive transfer are decisions, not runs of their own: a run's training depends
only on its start model, city, seed and config, so "selection, seed s" *is* the run from the
selected model with seed s. Every run is keyed by a hash of its resolved config and of the
training code; a finished run (``results.json``) is skipped, a killed one resumes from its
checkpoint, and a changed config is a new run in a new folder.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Optional

from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException
from tqdm import tqdm

from uav_tl import CONF_DIR
from uav_tl.agent.config import learns_maps
from uav_tl.agent.correction import TwinCorrection
from uav_tl.atomic import write_text
from uav_tl.cities.catalog import CityConfig, build_city, builtin_names
from uav_tl.config import compose_config
from uav_tl.library import GENERALIST_CITY, SQLiteLibrary
from uav_tl.ranges import range_errors
from uav_tl.reproduce.config import SLURM_SETTINGS, SUBMITIT_SETTINGS, ProtocolExperiment, ReproduceConfig
from uav_tl.transfer.config import strategy_for
from uav_tl.transfer.strategies import resolve_start

PACKAGE_DIR = Path(__file__).resolve().parent.parent
# code that does not change what a training run computes (a change here does not void runs)
_NOT_TRAINING = ("reproduce", "oran", "cli", "figures.py")


class ProtocolError(RuntimeError):
    """A protocol that cannot start or continue (bad preset, mixed code versions, failed runs)."""


def code_version() -> str:
    """A hash of everything a training run's numbers depend on: the package's training code, its
    shipped data and the training configs (not the reproduction's own code or the presets)."""
    h = hashlib.sha256()
    files = [
        p
        for p in sorted(PACKAGE_DIR.rglob("*"))
        if p.is_file()
        and "__pycache__" not in p.parts
        and (p.suffix == ".py" or "data" in p.relative_to(PACKAGE_DIR).parts[:1])
        and p.relative_to(PACKAGE_DIR).parts[0] not in _NOT_TRAINING
    ]
    files += [
        p
        for p in sorted(CONF_DIR.rglob("*.yaml"))
        if p.relative_to(CONF_DIR).parts[0] != "preset" and not p.name.startswith("reproduce")
    ]
    for p in files:  # named as in a source checkout, so a wheel install hashes the same
        name = f"conf/{p.relative_to(CONF_DIR)}" if p.is_relative_to(CONF_DIR) else p.relative_to(PACKAGE_DIR.parent)
        h.update(str(name).encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def git_commit() -> Optional[str]:
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=PACKAGE_DIR, capture_output=True, text=True, timeout=10
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=PACKAGE_DIR,
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return (commit + ("+dirty" if dirty else "")) if commit else None


def compose_training_config(overrides: list[str]):
    """The resolved training config ``python -m uav_tl.train <overrides>`` would run."""
    return compose_config("config", overrides)


@functools.lru_cache(maxsize=None)
def _resolved_training_config(overrides: tuple[str, ...]) -> dict:
    """Composed once per process for each set of overrides (about 0.1 s each; the protocol plans
    its runs, and the report plans them again)."""
    return OmegaConf.to_container(compose_training_config(list(overrides)), resolve=True)


def _override_value(value) -> str:
    """A value on a Hydra command line: strings quoted (a Slurm partition list ``a,b`` is one
    value, not a sweep)."""
    if isinstance(value, str):
        return "'" + value.replace("'", "\\'") + "'"
    return str(value)


def _slug(label: str) -> str:
    return label.replace("M_G^", "mg").replace("M_G", "mg").replace("/", "-").replace(" ", "")


@dataclass
class RunSpec:
    experiment: str
    stage: str
    city: str
    label: str  # "scratch", a source city, "M_G", "M_G^1", "generalist", ...
    strategy: str  # scratch | transfer | mg | generalist
    seed: int
    budget: int
    register: str = "none"
    source: Optional[str] = None  # the source model's city
    source_id: Optional[str] = None
    # a run over several cities at once (the generalist's training: +experiment=generalist cities=[...]);
    # empty: a run in ``city``
    cities: list[str] = field(default_factory=list)
    history: bool = True  # append the run to the library's transfer history
    extra: list[str] = field(default_factory=list)  # this run's own overrides, after the preset's
    key: str = ""
    run_id: str = ""
    config: dict = field(default_factory=dict)

    def overrides(self, library: Path, logger: list[str], extra: list[str]) -> list[str]:
        where = (
            ["+experiment=generalist", f"cities=[{','.join(self.cities)}]"] if self.cities else [f"city={self.city}"]
        )
        o = [
            f"+strategy={self.strategy}",
            *where,
            f"seed={self.seed}",
            f"train.max_episodes={self.budget}",
            f"library.path={library}",
            f"library.register={self.register}",
            f"library.history={str(self.history).lower()}",
            "train.progress=false",
            *logger,
            *extra,
            *self.extra,
        ]
        return o + ([f"source_id={self.source_id}"] if self.source_id else [])

    def resolve(self, library: Path, logger: list[str], extra: list[str], code: str) -> RunSpec:
        cfg = copy.deepcopy(_resolved_training_config(tuple(self.overrides(library, logger, extra))))
        keyed = {k: v for k, v in cfg.items() if k not in ("logger", "resume")}
        keyed["library"] = {k: v for k, v in cfg["library"].items() if k != "path"}
        keyed["train"] = {k: v for k, v in cfg["train"].items() if k != "progress"}
        self.key = hashlib.sha256(json.dumps({"code": code, "config": keyed}, sort_keys=True).encode()).hexdigest()[:16]
        self.run_id = f"{self.stage}-{_slug(self.label)}-s{self.seed}-{self.key[:10]}"
        self.config = cfg
        return self


@dataclass
class StagePlan:
    """What a new-city stage decided before its runs: the library it saw and the decisions."""

    city: str
    sources: list[dict]  # [{"city", "id", "converged"}] library city models, in library order
    mg_id: str
    decision: dict  # selection: chosen city/id, fallback, tau, scores, weights
    naive: dict  # str(seed) -> source city


class Progress:
    """Runs done / left and the time left, over the whole protocol; also ``progress.json``."""

    def __init__(self, total: int, path: Path):
        self.path, self.t0, self.new_done = path, time.time(), 0
        self.bar = tqdm(
            total=total,
            unit="run",
            desc="protocol",
            dynamic_ncols=True,
            file=sys.stderr,
            mininterval=1.0 if sys.stderr.isatty() else 30.0,
        )
        self.stage = ""

    def set_stage(self, stage: str) -> None:
        self.stage = stage
        self.bar.set_description(stage)

    def add_done(self, n: int, fresh: bool) -> None:
        if n <= 0:
            return
        self.bar.update(n)
        self.new_done += n if fresh else 0
        self.write()

    def eta_s(self) -> Optional[float]:
        left = self.bar.total - self.bar.n
        if self.new_done == 0:
            return None
        return left * (time.time() - self.t0) / self.new_done

    def write(self) -> None:
        eta = self.eta_s()
        write_text(
            self.path,
            json.dumps(
                {
                    "stage": self.stage,
                    "done": self.bar.n,
                    "total": self.bar.total,
                    "left": self.bar.total - self.bar.n,
                    "elapsed_s": time.time() - self.t0,
                    "eta_s": eta,
                },
                indent=1,
            ),
        )

    def close(self) -> None:
        self.write()
        self.bar.close()


def log(msg: str) -> None:
    print(f"[reproduce] {msg}", file=sys.stderr, flush=True)


class Protocol:
    """Runs (or resumes) every experiment of a preset into ``cfg.out``."""

    def __init__(self, cfg: ReproduceConfig, on_stage_done: Optional[Callable[[str, str], None]] = None):
        self.cfg, self.preset = cfg, cfg.preset
        self.out = Path(cfg.out).resolve()
        self.code = code_version()
        self.group = f"reproduce-{self.preset.name}-{self.code[:8]}"
        self.on_stage_done = on_stage_done
        self.failed: list[str] = []
        self.stage_times: list[dict] = []
        self.check_inputs()

    # ---------------------------------------------------------------- set-up
    def experiments(self) -> dict[str, ProtocolExperiment]:
        names = list(self.preset.experiments)
        if self.cfg.only:
            unknown = [n for n in self.cfg.only if n not in names]
            if unknown:
                raise ProtocolError(f"only={unknown}: preset {self.preset.name!r} has experiments {', '.join(names)}")
            names = [n for n in names if n in self.cfg.only]
        return {n: self.preset.experiments[n] for n in names}

    def check_inputs(self) -> None:
        errors = range_errors(self.cfg)
        if errors:
            raise ProtocolError("; ".join(errors))
        known = set(builtin_names())
        if not self.preset.experiments:
            raise ProtocolError(f"preset {self.preset.name!r} defines no experiments")
        for name, exp in self.experiments().items():
            for what in ("library", "new_cities"):
                bad = [c for c in getattr(exp, what) if c not in known]
                if bad:
                    raise ProtocolError(
                        f"unknown city {bad[0]!r} in preset.experiments.{name}.{what}; "
                        f"built-in cities: {', '.join(sorted(known))}"
                    )
            if exp.mg_city not in known:
                raise ProtocolError(f"unknown city {exp.mg_city!r} in preset.experiments.{name}.mg_city")
            if not exp.library or not exp.new_cities or not exp.seeds:
                raise ProtocolError(f"preset.experiments.{name} needs library, new_cities and seeds")
            if set(exp.library) & set(exp.new_cities):
                raise ProtocolError(f"preset.experiments.{name}: a city cannot be both in the library and new")
        self.check_launcher()

    def check_launcher(self) -> None:
        """The launcher and its settings compose with the worker's config: a setting of another
        launcher, or a typo in ``launcher.overrides``, stops here in one line, not in every job."""
        lc = self.cfg.launcher
        if lc.name.startswith("submitit") and importlib.util.find_spec("hydra_plugins.hydra_submitit_launcher") is None:
            raise ProtocolError(
                f"launcher={lc.name} needs Hydra's submitit launcher: pip install -e '.[slurm]' "
                "(or pip install hydra-submitit-launcher==1.2.0)"
            )
        if lc.name == "joblib":
            given = [k for k in (*SUBMITIT_SETTINGS, *SLURM_SETTINGS) if getattr(lc, k) is not None]
            if given:
                raise ProtocolError(
                    f"launcher.{given[0]} is a setting of the submitit launchers; add launcher=submitit_slurm "
                    "(or launcher=submitit_local)"
                )
        if lc.name == "submitit_local" and (left := [k for k in SLURM_SETTINGS if getattr(lc, k) is not None]):
            log(f"launcher=submitit_local: leaving out launcher.{', launcher.'.join(left)} (Slurm only)")
        for o in lc.overrides:
            if "=" not in o or not o.lstrip("+~").startswith("hydra."):
                raise ProtocolError(
                    f"launcher.overrides: {o!r} is not an override of hydra.* (e.g. hydra.launcher.constraint=skylake)"
                )
            try:
                sweep = OverridesParser.create().parse_override(o).is_sweep_override()
            except HydraException as err:
                raise ProtocolError(f"launcher.overrides: {o!r}: {str(err).splitlines()[0]}") from None
            if sweep:  # the worker's command is a multirun: a,b would launch every run twice
                key, _, value = o.partition("=")
                raise ProtocolError(f"launcher.overrides: {o!r} would be a sweep; quote the value: {key}='{value}'")
        overrides = ["run=check", "runs_dir=check", *self.launcher_args("check", "check", 1, 1)]
        try:
            compose_config("reproduce_worker", overrides, return_hydra_config=True)
        except (HydraException, OmegaConfBaseException) as err:
            lines = [line.strip().rstrip(".") for e in (err, err.__cause__) for line in str(e or "").splitlines()]
            detail = "; ".join(dict.fromkeys(line for line in lines if line))  # the cause names the key
            raise ProtocolError(f"launcher={lc.name}: {detail}") from None

    def launcher_args(self, experiment: str, stage: str, pending: int, threads: int) -> list[str]:
        """The Hydra overrides that launch a stage's ``pending`` runs: at most ``jobs`` at a time
        (joblib's ``n_jobs``; Slurm's ``array_parallelism``; submitit_local starts a multirun's
        jobs all at once, so the sweeper hands it ``jobs`` at a time), the ``launcher.*`` settings
        that are set, then ``launcher.overrides`` (which replace the protocol's own, key by key)."""
        lc = self.cfg.launcher
        n = max(1, min(self.cfg.jobs, pending))
        own: dict = {}
        if lc.name == "joblib":
            own["hydra.launcher.n_jobs"] = n
        elif lc.name == "submitit_local":
            own["hydra.sweeper.max_batch_size"] = n
        else:
            own["hydra.launcher.array_parallelism"] = n
            own["hydra.launcher.cpus_per_task"] = threads  # the runs' torch threads (num_threads)
        if lc.name != "joblib":
            own["hydra.launcher.name"] = f"uav-tl-{experiment}-{stage}"  # in squeue and submitit's logs
            for key in SUBMITIT_SETTINGS + (SLURM_SETTINGS if lc.name == "submitit_slurm" else ()):
                if getattr(lc, key) is not None:
                    own[f"hydra.launcher.{key}"] = _override_value(getattr(lc, key))
        theirs = {o.lstrip("+~").partition("=")[0] for o in lc.overrides}
        return [
            f"hydra/launcher={lc.name}",
            *(f"{k}={v}" for k, v in own.items() if k not in theirs),
            *lc.overrides,
        ]

    def check_manifest(self) -> dict:
        """One folder, one code version: results of different training code are never mixed."""
        path = self.out / "manifest.json"
        mine = {
            "code_version": self.code,
            "commit": git_commit(),
            "preset": self.preset.name,
            "wandb_group": self.group,
        }
        if path.exists():
            old = json.loads(path.read_text())
            if old.get("code_version") != self.code:
                raise ProtocolError(
                    f"{self.out} holds runs of another version of the training code ({old.get('code_version')}, "
                    f"commit {old.get('commit')}; this is {self.code}); results are never mixed: pass "
                    f"out=<a new folder>, or remove that one"
                )
            return old
        self.out.mkdir(parents=True, exist_ok=True)
        write_text(path, json.dumps({**mine, "created": time.time()}, indent=1))
        return mine

    def logger_overrides(self) -> list[str]:
        return [f"logger={self.cfg.tracker}"] + ([f"logger.group={self.group}"] if self.cfg.tracker == "wandb" else [])

    def planned_total(self) -> int:
        n = 0
        for exp in self.experiments().values():
            seeds, lib_seeds = len(exp.seeds), len(self.preset.library_seeds)
            n += len(exp.library) * lib_seeds + 1 + (lib_seeds if exp.generalist else 0)
            n += sum(self.stage_runs_at_most(exp, i) for i in range(len(exp.new_cities)))
            if exp.continual and len(exp.new_cities) > 1:
                n += (len(exp.new_cities) - 1) * (1 + seeds)
        return n

    def stage_runs_at_most(self, exp: ProtocolExperiment, i: int) -> int:
        """Runs of the i-th new city's stage: per seed scratch, M_G and the library's sources (all
        of them, or with sources=decided at most selection's pick and the seed's naive draw), and
        the generalist when the experiment has one."""
        sources = len(exp.library) + i
        per_seed = (sources if self.preset.sources == "all" else min(2, sources)) + 2 + int(exp.generalist)
        return len(exp.seeds) * per_seed

    # ---------------------------------------------------------------- running
    def run(self) -> None:
        self.check_manifest()
        self.progress = Progress(self.planned_total(), self.out / "progress.json")
        log(
            f"{self.preset.name} preset -> {self.out} ({self.progress.bar.total} runs; code {self.code}; "
            f"wandb group {self.group if self.cfg.tracker == 'wandb' else '(off)'})"
        )
        try:
            for name, exp in self.experiments().items():
                ExperimentRun(self, name, exp).run()
        finally:
            self.progress.close()
            write_text(self.out / "stage_times.json", json.dumps(self.load_stage_times() + self.stage_times, indent=1))
            self.stage_times = []

    def load_stage_times(self) -> list[dict]:
        path = self.out / "stage_times.json"
        return json.loads(path.read_text()) if path.exists() else []

    def launch(self, experiment: str, stage: str, specs: list[RunSpec], runs_dir: Path) -> None:
        """Run the specs that have no results yet, ``jobs`` at a time, as a multirun of the worker
        through the ``launcher`` (joblib, submitit_local or submitit_slurm)."""
        self.progress.set_stage(f"{experiment}/{stage}")
        runs_dir.mkdir(parents=True, exist_ok=True)
        for s in specs:
            d = runs_dir / s.run_id
            d.mkdir(exist_ok=True)
            if not (d / "run.json").exists():
                write_text(
                    d / "run.json",
                    json.dumps(
                        {
                            "spec": {k: v for k, v in asdict(s).items() if k != "config"},
                            "config": s.config,
                            "code_version": self.code,
                        },
                        indent=1,
                    ),
                )
        done = lambda s: (runs_dir / s.run_id / "results.json").exists()  # noqa: E731
        pending = [s for s in specs if not done(s)]
        self.progress.add_done(len(specs) - len(pending), fresh=False)
        if not pending:
            return
        t0 = time.time()
        logs = self.out / "logs"
        logs.mkdir(exist_ok=True)
        threads = max(int(s.config.get("num_threads", 1)) for s in pending)
        cmd = [
            sys.executable,
            "-m",
            "uav_tl.reproduce.worker",
            "-m",
            f"runs_dir={runs_dir}",
            "run=" + ",".join(s.run_id for s in pending),
            *self.launcher_args(experiment, stage, len(pending), threads),
        ]
        env = {**os.environ, "WANDB_SILENT": "true", "HYDRA_FULL_ERROR": "1"}
        # submitit_local's launcher returns at the first job that fails; its other jobs finish
        controllers = "submitit.local._local" if self.cfg.launcher.name == "submitit_local" else None
        with open(logs / f"{experiment}-{stage}.log", "a") as fh:
            proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env)
            tree, seen = ProcessTree(proc.pid), 0
            try:
                while proc.poll() is None or (controllers and tree.alive(controllers)):
                    time.sleep(1.0)
                    tree.scan()
                    now = sum(done(s) for s in pending)
                    self.progress.add_done(now - seen, fresh=True)
                    seen = now
            except BaseException:  # killed or interrupted: stop the runs too (they resume from their checkpoints)
                tree.scan()
                if proc.poll() is None:
                    proc.terminate()
                    proc.wait(timeout=60)
                tree.stop()
                raise
        now = sum(done(s) for s in pending)
        self.progress.add_done(now - seen, fresh=True)
        failed = [s.run_id for s in pending if not done(s)]
        self.failed += failed
        wall = time.time() - t0
        self.stage_times.append({"experiment": experiment, "stage": stage, "wall_s": wall, "runs": len(pending)})
        eta = self.progress.eta_s()
        where = f"{runs_dir}/<run>/error.json, {logs}" + (
            f" and submitit's logs in {runs_dir / '.submitit'}" if self.cfg.launcher.name.startswith("submitit") else ""
        )
        log(
            f"{experiment}/{stage}: {len(pending) - len(failed)} run(s) in {wall:.0f} s"
            + (f", {len(failed)} FAILED (see {where})" if failed else "")
            + f"; {self.progress.bar.n}/{self.progress.bar.total} done"
            + (f", about {eta / 60:.0f} min left" if eta is not None else "")
        )
        if proc.returncode != 0 and not failed:
            raise ProtocolError(
                f"the launcher of {experiment}/{stage} exited with {proc.returncode}; see "
                f"{logs / f'{experiment}-{stage}.log'}"
            )


class ProcessTree:
    """Every process a launch starts: the launcher's descendants, noted while they run (from
    ``/proc``; elsewhere nothing is noted), so that none outlives the launch. Without it, a
    launcher stopped early leaves its workers behind: joblib's loky processes finish their runs,
    and submitit_local's job controllers (which outlive the launcher by design) go on with theirs,
    into folders that the same command run again would start into too."""

    def __init__(self, root: int):
        self.root = root
        self.seen: dict[int, str] = {}  # pid -> its start time (a PID reused later is not ours)

    @staticmethod
    def _stat(pid: int) -> Optional[tuple[str, int, str]]:
        """(state, parent pid, start time) of a process, or None when it is gone."""
        try:
            text = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            return None
        fields = text[text.rindex(")") + 2 :].split()
        return fields[0], int(fields[1]), fields[19]

    def scan(self) -> None:
        procs = {}
        for entry in Path("/proc").glob("[0-9]*") if Path("/proc/self/stat").exists() else ():
            if (st := self._stat(int(entry.name))) is not None:
                procs[int(entry.name)] = st
        parents = {self.root, *self.seen}
        grew = True
        while grew:  # descendants of the launcher, and of the processes noted before (orphans' children)
            grew = False
            for pid, (_, ppid, start) in procs.items():
                if ppid in parents and pid not in parents:
                    self.seen.setdefault(pid, start)
                    parents.add(pid)
                    grew = True

    def alive(self, command: str = "") -> list[int]:
        """The noted processes still running (zombies are not), those whose command line holds
        ``command`` if given."""
        out = []
        for pid, start in self.seen.items():
            st = self._stat(pid)
            if st is None or st[0] == "Z" or st[2] != start:
                continue
            if command:
                try:
                    if command.encode() not in Path(f"/proc/{pid}/cmdline").read_bytes():
                        continue
                except OSError:
                    continue
            out.append(pid)
        return out

    def stop(self, grace_s: float = 10.0) -> None:
        """SIGTERM and SIGINT to each (a submitit job ignores SIGTERM and stops on SIGINT), then
        SIGKILL to what is left after ``grace_s``; a run stopped at any moment resumes from its
        checkpoint."""
        for sigs in ((signal.SIGTERM, signal.SIGINT), (signal.SIGKILL,)):
            for pid in self.alive():
                for sig in sigs:
                    try:
                        os.kill(pid, sig)
                    except ProcessLookupError:
                        pass
            deadline = time.time() + grace_s
            while self.alive() and time.time() < deadline:
                time.sleep(0.1)


class ExperimentRun:
    def __init__(self, protocol: Protocol, name: str, exp: ProtocolExperiment):
        self.p, self.name, self.exp = protocol, name, exp
        self.root = protocol.out / name
        self.runs_dir = self.root / "runs"
        self.lib_specs = self.library_specs()
        self.generalist_specs = self.generalist_training_specs() if exp.generalist else []
        lib_hash = hashlib.sha256(",".join(sorted(s.key for s in self.lib_specs)).encode()).hexdigest()[:10]
        # another library config, another library; the generalist is not in the hash: turning it
        # on adds it to the library there is (no city model or decision depends on it)
        self.library_path = self.root / f"library-{lib_hash}"
        for s in self.lib_specs + self.generalist_specs:
            s.config["library"]["path"] = str(self.library_path)

    def spec(self, **kw) -> RunSpec:
        return RunSpec(experiment=self.name, **kw).resolve(
            getattr(self, "library_path", Path("unset")),
            self.p.logger_overrides(),
            list(self.p.preset.run_overrides),
            self.p.code,
        )

    def library_specs(self) -> list[RunSpec]:
        pre = self.p.preset
        specs = [
            self.spec(
                stage="library",
                city=c,
                label=c,
                strategy=strategy_for("nothing"),
                seed=s,
                budget=pre.scratch_episodes,
                register="city",
            )
            for c in self.exp.library
            for s in pre.library_seeds
        ]
        # M_G once (each registration is a new version of the fallback)
        specs.append(
            self.spec(
                stage="library",
                city=self.exp.mg_city,
                label="M_G",
                strategy=strategy_for("nothing"),
                seed=pre.library_seeds[0],
                budget=pre.scratch_episodes,
                register="fallback",
            )
        )
        return specs

    def generalist_training_specs(self) -> list[RunSpec]:
        """One generalist per library seed, over every library city at once (conf/experiment/
        generalist.yaml's command: ``+strategy=scratch +experiment=generalist cities=[...]``)."""
        pre = self.p.preset
        wall = [f"train.max_wall_s={pre.generalist_wall_s}"] if pre.generalist_wall_s else []
        return [
            self.spec(
                stage="library",
                city=GENERALIST_CITY,
                label="generalist",
                strategy=strategy_for("nothing"),
                seed=s,
                budget=pre.generalist_episodes,
                register="generalist",
                cities=list(self.exp.library),
                extra=wall,
            )
            for s in pre.library_seeds
        ]

    def generalist_ids(self) -> dict[int, str]:
        """Library seed -> the library id of the generalist its run registered (the seeds whose
        run has finished and registered one)."""
        out = {}
        for s in self.generalist_specs:
            path = self.runs_dir / s.run_id / "results.json"
            if path.exists():
                entry = json.loads(path.read_text()).get("library_entry") or {}
                if entry.get("id"):
                    out[s.seed] = entry["id"]
        return out

    def generalist_network(self) -> Optional[str]:
        """The kind of network the generalists' runs train (from the first one that saved its config):
        ``agent.network``, or the model of a learner of the maps (``agent=mapping``: ``twin_correction``)."""
        for s in self.generalist_specs:
            path = self.runs_dir / s.run_id / "config.json"
            if path.exists():
                agent = json.loads(path.read_text()).get("agent", {})
                if learns_maps(agent.get("algorithm", "")):
                    return TwinCorrection.signature_for()["kind"]
                return agent.get("network")
        return None

    def generalist_for(self, seed: int) -> Optional[tuple[int, str]]:
        """(library seed, id) of the generalist a new city's run with ``seed`` starts from, None
        while there is none: the i-th seed takes the generalist of library seed i mod n (with one
        library seed, every seed starts from the same generalist, as every transfer run starts from
        the same library model)."""
        ids, lib_seeds = self.generalist_ids(), list(self.p.preset.library_seeds)
        lib_seed = lib_seeds[self.exp.seeds.index(seed) % len(lib_seeds)]
        return (lib_seed, ids[lib_seed]) if lib_seed in ids else None

    def library(self):
        return SQLiteLibrary(self.library_path)

    def run(self) -> None:
        self.root.mkdir(parents=True, exist_ok=True)
        # the generalists first: the longest runs of the stage start first
        self.p.launch(self.name, "library", self.generalist_specs + self.lib_specs, self.runs_dir)
        self.stop_if_failed("library")
        lib = self.library()
        if lib.fallback() is None or not lib.similarity_entries():
            raise ProtocolError(f"{self.name}: the library stage left no M_G or no city model in {self.library_path}")
        missing = [s for s in self.generalist_specs if s.seed not in self.generalist_ids()]
        if missing:
            run_dir = self.runs_dir / missing[0].run_id
            entry = json.loads((run_dir / "results.json").read_text()).get("library_entry") or {}
            raise ProtocolError(
                f"{self.name}: the generalist of library seed {missing[0].seed} finished but was not registered "
                f"({entry.get('refused', 'no library entry in its results')}); remove {run_dir} to train it again"
            )
        for i, city in enumerate(self.exp.new_cities):
            plan = self.plan_stage(city)
            specs = self.stage_specs(plan)
            self.p.progress.bar.total -= self.p.stage_runs_at_most(self.exp, i) - len(specs)  # the plan knows
            self.p.launch(self.name, city, specs, self.runs_dir)
            self.stop_if_failed(city)
        if self.exp.continual and len(self.exp.new_cities) > 1:
            self.run_continual()

    def stop_if_failed(self, stage: str) -> None:
        if not self.p.failed:
            return
        raise ProtocolError(
            f"{self.name}/{stage}: {len(self.p.failed)} run(s) failed ({', '.join(self.p.failed[:3])}"
            f"{' ...' if len(self.p.failed) > 3 else ''}); fix the cause and run the same command again"
        )

    # ---------------------------------------------------------------- new-city stages
    def stage_file(self, city: str) -> Path:
        return self.root / "stages" / f"{city}.json"

    def plan_stage(self, city: str) -> StagePlan:
        """The decisions of a stage, taken once with the library as it stood and kept (a resumed
        protocol does not re-decide with a library that later stages have grown)."""
        path = self.stage_file(city)
        if path.exists():
            return StagePlan(**json.loads(path.read_text()))
        lib = self.library()
        features = build_city(CityConfig(name=city, source="builtin")).features()
        extra = [*self.p.logger_overrides(), *self.p.preset.run_overrides]
        base = [f"city={city}", f"library.path={self.library_path}", *extra]

        def decide(strategy: str, more: list[str]):
            cfg = OmegaConf.to_object(compose_training_config([f"+strategy={strategy}", *base, *more]))
            return resolve_start(cfg, features, lib)

        sel = decide(strategy_for("most_similar"), [])
        naive = {  # naive transfer's draw per seed: a random library model
            str(s): decide(
                strategy_for("another_city"), ["strategy.naive_pick=random", "strategy.selectable=all", f"seed={s}"]
            ).entry.city
            for s in self.exp.seeds
        }
        mg = lib.fallback()
        order = [*self.exp.library, *self.exp.new_cities]
        sources = sorted(
            (
                {"city": e.city, "id": e.id, "converged": e.converged}
                for e in lib.similarity_entries()
                if e.city != city
            ),
            key=lambda s: order.index(s["city"]) if s["city"] in order else len(order),
        )
        decision = {
            **{k: (None if isinstance(v, float) and v != v else v) for k, v in sel.decision.items()},
            "chosen": sel.entry.city if not sel.decision.get("fallback") else "M_G",
            "chosen_id": sel.entry.id,
            "pool": "converged library models (strategy.selectable=converged)",
        }
        plan = StagePlan(city=city, sources=sources, mg_id=mg.id, decision=decision, naive=naive)
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text(path, json.dumps(asdict(plan), indent=1))
        return plan

    def stage_specs(self, plan: StagePlan) -> list[RunSpec]:
        """A new city's runs, per seed: from scratch, from each library model the preset's sources take,
        from M_G and from the generalist (where there is one). Selection and naive transfer are not runs
        of their own: the report reads them from these (the sources they picked)."""
        pre, chosen = self.p.preset, plan.decision["chosen_id"]
        specs = []
        for seed in self.exp.seeds:
            run = functools.partial(self.spec, stage=plan.city, city=plan.city, seed=seed)
            transfer = functools.partial(run, budget=pre.transfer_episodes)
            specs.append(run(label="scratch", strategy=strategy_for("nothing"), budget=pre.scratch_episodes))
            for src in plan.sources:
                if pre.sources == "decided" and src["id"] != chosen and src["city"] != plan.naive.get(str(seed)):
                    continue  # neither selection nor this seed's naive draw picked it
                register = "city" if src["id"] == chosen else "none"
                specs.append(
                    transfer(
                        label=src["city"],
                        strategy=strategy_for("given"),
                        source=src["city"],
                        source_id=src["id"],
                        register=register,
                    )
                )
            register = "city" if plan.mg_id == chosen else "none"
            mg = dict(source=self.exp.mg_city, source_id=plan.mg_id, register=register)
            specs.append(transfer(label="M_G", strategy=strategy_for("fallback"), **mg))
            start = self.generalist_for(seed) if self.exp.generalist else None
            if start is not None:  # a new city is never a library city: the generalist never saw it
                # history=False: not a transfer between two cities (learned weights fit those)
                gen = dict(source=GENERALIST_CITY, source_id=start[1], history=False)
                specs.append(transfer(label="generalist", strategy=strategy_for("generalist"), **gen))
        return specs

    def planned(self) -> dict[str, list[RunSpec]]:
        """The specs of every stage planned so far (the report's view of this experiment)."""
        out = {"library": self.lib_specs}
        if self.generalist_specs:
            out["generalist"] = self.generalist_specs
        for city in self.exp.new_cities:
            if self.stage_file(city).exists():
                out[city] = self.stage_specs(self.plan_stage(city))
        if self.exp.continual and len(self.exp.new_cities) > 1 and self.library_path.exists():
            specs = self.continual_specs()
            if specs:
                out["continual"] = specs
        return out

    # ---------------------------------------------------------------- continual learning
    def cl_overrides(self) -> list[str]:
        return [f"cl.{k}={v}" for k, v in asdict(self.p.preset.cl).items()]

    def cl_versions(self) -> list:
        """M_G and the versions CL made from it, in order (M_G, M_G^1, ...)."""
        versions = self.library().versions(self.exp.mg_city, "fallback")
        return versions[:1] + [v for v in versions if v.extra.get("folded")][: len(self.exp.new_cities) - 1]

    def continual_specs(self) -> list[RunSpec]:
        *_, target = self.exp.new_cities
        return [
            self.spec(
                stage="continual",
                city=target,
                label=f"M_G^{k}",
                strategy=strategy_for("fallback"),
                seed=seed,
                budget=self.p.preset.transfer_episodes,
                source=self.exp.mg_city,
                source_id=v.id,
            )
            for k, v in enumerate(self.cl_versions()[1:], start=1)
            for seed in self.exp.seeds
        ]

    def cl_command(self, city: str, run_dir: Path) -> list[str]:
        """The command that folds ``city`` into M_G in this experiment's library."""
        return [
            sys.executable,
            "-m",
            "uav_tl.continual",
            f"new_city={city}",
            f"library_path={self.library_path}",
            f"seed={self.p.preset.cl_seed}",
            *self.cl_overrides(),
            f"hydra.run.dir={run_dir}",
        ]

    def run_continual(self) -> None:
        *fold, target = self.exp.new_cities
        cl_hash = hashlib.sha256(
            json.dumps([self.p.code, asdict(self.p.preset.cl), self.p.preset.cl_seed, str(self.library_path)]).encode()
        ).hexdigest()[:10]
        self.p.progress.set_stage(f"{self.name}/continual")
        for k, city in enumerate(fold, start=1):
            run_dir = self.root / "continual" / f"{k}-{city}-{cl_hash}"
            if (run_dir / "results.json").exists():
                self.p.progress.add_done(1, fresh=False)
                continue
            lib = self.library()
            folded = lib.fallback().extra.get("folded", [])
            if folded != fold[: k - 1]:
                raise ProtocolError(
                    f"{self.name}/continual: M_G in {self.library_path} has folded {folded}, "
                    f"expected {fold[: k - 1]}; the library was changed outside the protocol"
                )
            t0 = time.time()
            cmd = self.cl_command(city, run_dir)
            with open(self.p.out / "logs" / f"{self.name}-continual.log", "a") as fh:
                code = subprocess.call(cmd, stdout=fh, stderr=subprocess.STDOUT)
            if code != 0 or not (run_dir / "results.json").exists():
                raise ProtocolError(
                    f"{self.name}/continual: folding {city} into M_G failed (exit {code}); see "
                    f"{self.p.out / 'logs' / f'{self.name}-continual.log'}"
                )
            self.p.stage_times.append(
                {"experiment": self.name, "stage": f"continual-{city}", "wall_s": time.time() - t0, "runs": 1}
            )
            self.p.progress.add_done(1, fresh=True)
            log(f"{self.name}/continual: M_G^{k} = M_G + {', '.join(fold[:k])} in {time.time() - t0:.0f} s")
        specs = self.continual_specs()
        self.p.launch(self.name, "continual", specs, self.runs_dir)
        self.stop_if_failed("continual")
