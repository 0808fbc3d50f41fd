"""``python -m uav_tl.build_library``: train the library's scratch models and the fallback M_G.

    python -m uav_tl.build_library                               # the paper's library + M_G
    python -m uav_tl.build_library york ottawa --seeds 0,1 --jobs 2
    python -m uav_tl.build_library --no-mg --library /data/lib -- train.max_wall_s=60

Each city is trained from scratch (``+strategy=scratch``) and registered as a city model; M_G
is trained from scratch in ``synthetic_average`` and registered as the fallback. Runs go
through Hydra's joblib launcher (``--jobs`` at a time) into ``<library>/runs/``; the command is
resumable: a (city, seed) already in the library is skipped, and a run killed midway resumes
from its checkpoint. Extra Hydra overrides follow ``--``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys

from uav_tl import CONF_DIR
from uav_tl.cities.catalog import LIBRARY_CITIES
from uav_tl.library import open_library

MG_CITY = "synthetic_average"
CITY_CONF_DIR = CONF_DIR / "city"  # the training runs' city=<name>


def known_cities() -> list[str]:
    return sorted(p.stem for p in CITY_CONF_DIR.glob("*.yaml"))


def _seeds(text: str) -> list[int]:
    try:
        return [int(s) for s in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def pending(library, cities: list[str], seeds: list[int], kind: str) -> list[tuple[str, int]]:
    done = {(e.city, e.seed) for e in library.list(kind=kind)}
    return [(c, s) for c in cities for s in seeds if (c, s) not in done]


def sweep(cities: list[str], seeds: list[int], register: str, root: str, jobs: int, extra: list[str]) -> int:
    cmd = [
        sys.executable,
        "-m",
        "uav_tl.train",
        "-m",
        "+strategy=scratch",
        f"city={','.join(cities)}",
        f"seed={','.join(map(str, seeds))}",
        f"library.path={root}",
        f"library.register={register}",
        "resume=true",
        "train.progress=false",
        f"hydra.sweep.dir={root}/runs/{register}",
        "hydra.sweep.subdir=${city.name}-seed${seed}",
        "hydra/launcher=joblib",
        f"hydra.launcher.n_jobs={jobs}",
        *extra,
    ]
    print("[build_library] " + " ".join(cmd), flush=True)
    return subprocess.call(cmd)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(prog="python -m uav_tl.build_library", description=__doc__.split("\n\n")[0])
    ap.add_argument("cities", nargs="*", default=list(LIBRARY_CITIES))
    ap.add_argument("--seeds", default=[0], type=_seeds, help="comma-separated seeds per city")
    ap.add_argument("--jobs", type=int, default=2, help="runs at a time (joblib launcher)")
    ap.add_argument(
        "--library", default=None, help="library folder (default: $UAV_TL_LIBRARY or ~/.local/share/uav-tl/library)"
    )
    ap.add_argument("--no-mg", action="store_true", help="do not train the fallback model M_G")
    argv = list(sys.argv[1:] if argv is None else argv)
    extra = argv[argv.index("--") + 1 :] if "--" in argv else []  # Hydra overrides for every run
    args = ap.parse_args(argv[: argv.index("--")] if "--" in argv else argv)
    seeds, available = args.seeds, known_cities()
    if unknown := [c for c in args.cities if c not in available]:  # before the library folder is made
        sys.exit(
            f"uav-tl: unknown {'city' if len(unknown) == 1 else 'cities'} {', '.join(map(repr, unknown))} "
            f"(available: {', '.join(available)})"
        )
    library = open_library(args.library)
    root = str(library.root)
    todo = pending(library, args.cities, seeds, "city")
    mg_todo = [] if args.no_mg else pending(library, [MG_CITY], seeds, "fallback")
    print(
        f"[build_library] library {root}: {len(todo)} city model(s) and {len(mg_todo)} M_G run(s) to train; "
        f"{len(args.cities) * len(seeds) - len(todo)} already there",
        flush=True,
    )
    status = 0
    for cities_seeds, register in ((todo, "city"), (mg_todo, "fallback")):
        for seed in sorted({s for _, s in cities_seeds}):
            cities = [c for c, s in cities_seeds if s == seed]
            status |= sweep(cities, [seed], register, root, args.jobs, extra)
    library = open_library(args.library)
    print(
        f"[build_library] now {len(library.list(kind='city'))} city model(s), "
        f"{len(library.list(kind='fallback'))} M_G version(s)",
        flush=True,
    )
    sys.exit(status)


if __name__ == "__main__":
    main()
