"""``python -m uav_tl.build_library``: train the library's scratch models and the fallback M_G.

    python -m uav_tl.build_library                               # the paper's library + M_G
    python -m uav_tl.build_library york ottawa --seeds 0,1 --jobs 2
    python -m uav_tl.build_library york district.osm --no-mg     # your own OpenStreetMap file too
    python -m uav_tl.build_library --no-mg --library /data/lib -- train.max_wall_s=60
    python -m uav_tl.build_library --generalist                  # one map-aware model over the cities

Each city (a ``conf/city`` name, or an ``.osm``/``.osm.bz2`` file, run as ``city=osm
city.osm_file=<file>``) is trained from scratch (``+strategy=scratch``) and registered as a city
model; M_G is trained from scratch in ``synthetic_average`` and registered as the fallback. Runs
go through Hydra's joblib launcher (``--jobs`` at a time) into ``<library>/runs/``, each printing
a progress line every ``--progress-every`` seconds; at the end every run is reported (converged,
T_adapt, or failed with its log), and the command exits non-zero if any run failed. It is
resumable: a (city, seed) already in the library is skipped, and a run killed midway resumes from
its checkpoint. Extra Hydra overrides follow ``--``.

``--generalist`` trains, instead, one generalist per seed over all the given cities at once
(``+experiment=generalist cities=[...]``: on the twin task one mapping learner with one model of
where the prior errs, docs/twin.md), registered as kind "generalist" (``+strategy=generalist``
starts from it). The oracle task's generalist is a training run of its own
(``python -m uav_tl.train +strategy=scratch +experiment=generalist_oracle``, docs/generalist.md).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from uav_tl import CONF_DIR
from uav_tl.agent.interface import network_signature_for
from uav_tl.cities.catalog import LIBRARY_CITIES
from uav_tl.cities.osm import is_osm_file, osm_city_name
from uav_tl.cli.version import version_line
from uav_tl.config import compose_experiment
from uav_tl.library import of_network, open_library

MG_CITY = "synthetic_average"
CITY_CONF_DIR = CONF_DIR / "city"  # the training runs' city=<name>


def known_cities() -> list[str]:
    return sorted(p.stem for p in CITY_CONF_DIR.glob("*.yaml") if p.stem != "osm")


@dataclass(frozen=True)
class CityArg:
    """One city of the command line: a ``conf/city`` name or an OSM file."""

    name: str  # the city's name in the library (an OSM file's: from the file)
    osm_file: str | None = None

    def overrides(self) -> list[str]:
        return ["city=osm", f"city.osm_file={self.osm_file}"] if self.osm_file else [f"city={self.name}"]


def city_args(cities: list[str]) -> list[CityArg]:
    """The cities named on the command line; an unknown name or a missing file stops in one line."""
    available, out, unknown = known_cities(), [], []
    for c in cities:
        if is_osm_file(c):
            if not Path(c).is_file():
                sys.exit(f"uav-tl: no such OSM file: {c}")
            out.append(CityArg(osm_city_name(c), str(Path(c).resolve())))
        elif c in available:
            out.append(CityArg(c))
        else:
            unknown.append(c)
    if unknown:
        sys.exit(
            f"uav-tl: unknown {'city' if len(unknown) == 1 else 'cities'} {', '.join(map(repr, unknown))} "
            f"(available: {', '.join(available)}; or an OpenStreetMap file, .osm or .osm.bz2)"
        )
    return out


def _seeds(text: str) -> list[int]:
    try:
        return [int(s) for s in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def pending(library, cities: list[str], seeds: list[int], kind: str) -> list[tuple[str, int]]:
    done = {(e.city, e.seed) for e in library.list(kind=kind)}
    return [(c, s) for c in cities for s in seeds if (c, s) not in done]


def sweep(
    cities: list[CityArg], seeds: list[int], register: str, root: str, jobs: int, progress_s: float, extra: list[str]
) -> int:
    """One Hydra multirun: the named cities together, an OSM file alone (its own overrides)."""
    if cities[0].osm_file:
        city = cities[0].overrides()
    else:
        city = [f"city={','.join(c.name for c in cities)}"]
    cmd = [
        sys.executable,
        "-m",
        "uav_tl.train",
        "-m",
        "+strategy=scratch",
        *city,
        f"seed={','.join(map(str, seeds))}",
        f"library.path={root}",
        f"library.register={register}",
        "resume=true",
        f"train.progress_every_s={progress_s}",  # a line per run every so often, not interleaved bars
        f"hydra.sweep.dir={root}/runs/{register}",
        "hydra.sweep.subdir=${city.name}-seed${seed}",
        "hydra/launcher=joblib",
        f"hydra.launcher.n_jobs={jobs}",
        *extra,
    ]
    print("[build_library] " + " ".join(cmd), flush=True)
    return subprocess.call(cmd)


def run_report(root: str, register: str, city: str, seed: int, registered: bool) -> tuple[bool, str]:
    """(ok, one line) for one run: registered with its T_adapt, else why not and where its log is."""
    run_dir = Path(root) / "runs" / register / f"{city}-seed{seed}"
    results = run_dir / "results.json"
    what = "M_G" if register == "fallback" else "city model"
    if registered and results.is_file():
        r = json.loads(results.read_text())
        t = r.get("t_adapt_episodes")
        done = f"converged, T_adapt = {t} episodes" if t is not None else "did NOT converge within its budget"
        return True, f"{city} seed {seed}: {what} registered; {done} ({r['counters']['episodes']} episodes)"
    if registered:
        return True, f"{city} seed {seed}: {what} registered"
    if results.is_file():
        r = json.loads(results.read_text())
        why = (r.get("library_entry") or {}).get("refused", "its model was not registered")
        return False, f"{city} seed {seed}: FAILED, {why} (run folder {run_dir})"
    logs = sorted(run_dir.glob("*.log"))
    where = f"see {logs[0]}" if logs else f"no run folder at {run_dir}" if not run_dir.is_dir() else f"see {run_dir}"
    return False, f"{city} seed {seed}: FAILED, the run did not finish ({where})"


def generalist_run(
    cities: list[CityArg], seed: int, root: str, progress_s: float, extra: list[str], experiment: str = "generalist"
) -> int:
    """One generalist training run over ``cities`` (resumed if its folder holds a checkpoint):
    ``+experiment=<experiment>``, the twin task's (``generalist``) or the oracle task's."""
    names = [c.osm_file or c.name for c in cities]
    cmd = [
        sys.executable,
        "-m",
        "uav_tl.train",
        "+strategy=scratch",
        f"+experiment={experiment}",
        f"cities=[{','.join(names)}]",
        f"seed={seed}",
        f"library.path={root}",
        "resume=true",
        f"train.progress_every_s={progress_s}",
        f"hydra.run.dir={generalist_dir(root, seed, experiment)}",
        *extra,
    ]
    print("[build_library] " + " ".join(cmd), flush=True)
    return subprocess.call(cmd)


def generalist_dir(root: str, seed: int, experiment: str = "generalist") -> Path:
    return Path(root) / "runs" / experiment / f"seed{seed}"


def generalists_over(library, names: list[str], network: dict | None = None) -> dict[int, object]:
    """The library's generalists trained over exactly the cities ``names`` (in that order), of
    ``network`` (None: any), the newest of each seed."""
    entries = of_network(library.list(kind="generalist"), network)
    return {e.seed: e for e in entries if e.extra.get("train_cities") == names}


def build_generalists(
    library,
    cities: list[CityArg],
    seeds: list[int],
    progress_s: float,
    extra: list[str],
    experiment: str = "generalist",
) -> int:
    """Train the generalists of ``seeds`` over ``cities`` not in the library yet; the number that failed."""
    names = [c.name for c in cities]
    cfg = compose_experiment(["+strategy=scratch", f"+experiment={experiment}", *extra])
    network = network_signature_for(cfg.agent, cfg.env)  # the twin task's and the oracle's are not the same
    todo = [s for s in seeds if s not in generalists_over(library, names, network)]
    root = str(library.root)
    print(
        f"[build_library] library {root}: {len(todo)} generalist run(s) over {', '.join(names)} to train; "
        f"{len(seeds) - len(todo)} already there",
        flush=True,
    )
    for seed in todo:
        generalist_run(cities, seed, root, progress_s, extra, experiment)
    library = open_library(root)
    done = generalists_over(library, names, network)
    failed = 0
    for seed in todo:
        results = generalist_dir(root, seed, experiment) / "results.json"
        if seed in done and results.is_file():
            r = json.loads(results.read_text())
            t = r.get("t_adapt_episodes")
            how = (
                f"converged in every city, T_adapt = {t} episodes"
                if t is not None
                else "did NOT converge in every city"
            )
            print(f"[build_library] generalist seed {seed}: registered; {how} ({r['counters']['episodes']} episodes)")
        else:
            failed += 1
            print(
                f"[build_library] generalist seed {seed}: FAILED (run folder {generalist_dir(root, seed, experiment)})"
            )
    print(f"[build_library] now {len(library.list(kind='generalist'))} generalist(s)", flush=True)
    return failed


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(prog="python -m uav_tl.build_library", description=__doc__.split("\n\n")[0])
    ap.add_argument("--version", action="version", version=version_line())
    ap.add_argument(
        "cities",
        nargs="*",
        default=list(LIBRARY_CITIES),
        help="conf/city names or OpenStreetMap files (.osm, .osm.bz2)",
    )
    ap.add_argument("--seeds", default=[0], type=_seeds, help="comma-separated seeds per city")
    ap.add_argument("--jobs", type=int, default=2, help="runs at a time (joblib launcher)")
    ap.add_argument(
        "--library", default=None, help="library folder (default: $UAV_TL_LIBRARY or ~/.local/share/uav-tl/library)"
    )
    ap.add_argument("--no-mg", action="store_true", help="do not train the fallback model M_G")
    ap.add_argument(
        "--generalist",
        action="store_true",
        help="instead: one generalist per seed over all the cities (+experiment=generalist)",
    )
    ap.add_argument(
        "--generalist-experiment",
        default="generalist",
        choices=("generalist", "generalist_oracle"),
        help="with --generalist: the twin task's generalist (the default) or the oracle task's (env=crop agent=vin)",
    )
    ap.add_argument("--progress-every", type=float, default=30.0, help="seconds between a run's progress lines")
    argv = list(sys.argv[1:] if argv is None else argv)
    extra = argv[argv.index("--") + 1 :] if "--" in argv else []  # Hydra overrides for every run
    args = ap.parse_args(argv[: argv.index("--")] if "--" in argv else argv)
    seeds = args.seeds
    cities = city_args(args.cities)  # before the library folder is made
    by_name = {c.name: c for c in cities}
    library = open_library(args.library)
    if args.generalist:
        failed = build_generalists(library, cities, seeds, args.progress_every, extra, args.generalist_experiment)
        sys.exit(1 if failed else 0)
    root = str(library.root)
    todo = pending(library, list(by_name), seeds, "city")
    mg_todo = [] if args.no_mg else pending(library, [MG_CITY], seeds, "fallback")
    print(
        f"[build_library] library {root}: {len(todo)} city model(s) and {len(mg_todo)} M_G run(s) to train; "
        f"{len(by_name) * len(seeds) - len(todo)} already there",
        flush=True,
    )
    for cities_seeds, register in ((todo, "city"), (mg_todo, "fallback")):
        for seed in sorted({s for _, s in cities_seeds}):
            these = [by_name.get(c, CityArg(c)) for c, s in cities_seeds if s == seed]  # M_G's city: a name
            named = [c for c in these if not c.osm_file]
            files = [[c] for c in these if c.osm_file]  # each file its own sweep (its own overrides)
            for group in ([named] if named else []) + files:
                sweep(group, [seed], register, root, args.jobs, args.progress_every, extra)
    library = open_library(args.library)
    failed = 0
    for cities_seeds, register in ((todo, "city"), (mg_todo, "fallback")):
        done = {(e.city, e.seed) for e in library.list(kind=register)}
        for city, seed in cities_seeds:
            ok, line = run_report(root, register, city, seed, (city, seed) in done)
            failed += not ok
            print(f"[build_library] {line}", flush=True)
    print(
        f"[build_library] now {len(library.list(kind='city'))} city model(s), "
        f"{len(library.list(kind='fallback'))} M_G version(s)" + (f"; {failed} run(s) FAILED" if failed else ""),
        flush=True,
    )
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
