"""``python -m uav_tl.oran``: run the RICs, or play a UAV entering a city.

    python -m uav_tl.oran serve [--host 127.0.0.1] [--port 8710] [--library DIR] [--token T]
    python -m uav_tl.oran deploy --city ottawa [--quick | --episodes N --cl-rounds R] [--url URL]

``serve`` runs both RICs behind one HTTP service, on loopback unless ``--host`` says otherwise.
Writes need the token (``--token`` or ``$UAV_TL_ORAN_TOKEN``; ``serve`` makes one up and prints it
when neither is set). ``deploy`` runs the RICs in process unless ``--url`` names a running service.
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import logging
import os
import secrets
import sys
from typing import NoReturn

from uav_tl.cities.catalog import builtin_names
from uav_tl.cli.config_errors import load_plugins_or_exit
from uav_tl.cli.version import version_line
from uav_tl.continual.config import CLConfig, quick_cl
from uav_tl.oran.config import DEFAULT_HOST, DEFAULT_PORT, TOKEN_ENV
from uav_tl.training.config import BUDGETS

QUICK_TL = {"episodes": 600, "max_wall_s": 240.0}  # --quick: minutes on 2 cores
# --quick: cl=quick, the one quick continual-learning setting (a CL job names these three)
QUICK_CL = {k: getattr(CLConfig(**quick_cl()), k) for k in ("rounds", "local_episodes", "eval_every")}


class _Parser(argparse.ArgumentParser):
    """argparse's refusals (exit status 2) in one line, the project's way: no usage block (``--help``
    shows it)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"uav-tl: {self.prog}: {message}\n")


def _port(text: str) -> int:
    """``--port``: a TCP port, 0 to 65535 (0: any free port); uvicorn overflowed on 99999 and -1."""
    try:
        port = int(text)
    except ValueError:
        port = None
    if port is None or not 0 <= port <= 65535:
        shown = repr(text) if port is None else str(port)
        raise argparse.ArgumentTypeError(f"{shown} is not a port number (0 to 65535; 0: any free port)")
    return port


def _builtin_city(name: str) -> str:
    """``deploy --city``: a built-in city (the scenario builds it to report its features)."""
    if name not in builtin_names():
        raise argparse.ArgumentTypeError(f"unknown city {name!r} (built-in cities: {', '.join(builtin_names())})")
    return name


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _config(args, **kw):
    from uav_tl.oran.config import ORANConfig

    return ORANConfig(
        library=args.library, state_dir=args.state_dir, token=args.token, decision_budget_ms=args.budget_ms, **kw
    )


def _overrides(pairs: list[str]) -> dict:
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep:
            raise SystemExit(f"uav-tl: --set takes key=value, got {pair!r}")
        try:
            out[key] = json.loads(value)
        except ValueError:
            out[key] = value
    return out


def serve(args) -> None:
    import uvicorn

    from uav_tl.oran.app import create_app

    if not _is_loopback(args.host):
        bar = "!" * 78
        print(
            f"{bar}\nuav-tl: WARNING: listening on {args.host}:{args.port}, BEYOND LOOPBACK.\n"
            "  Anyone who can reach this machine can read the library's models and ask for decisions;\n"
            "  writes (A1 policies, jobs, uploads) still need the token. Traffic is plain HTTP (no TLS).\n"
            f"  Leave out --host (or use --host {DEFAULT_HOST}) to stay local.\n{bar}",
            file=sys.stderr,
            flush=True,
        )
    token = args.token or os.environ.get(TOKEN_ENV)
    if not token:
        token = secrets.token_urlsafe(24)
        print(
            f"uav-tl: no --token or ${TOKEN_ENV} given; this service's write token is:\n  {token}\n"
            f"  (clients: export {TOKEN_ENV}={token})",
            file=sys.stderr,
            flush=True,
        )
    args.token = token
    logging.basicConfig(
        level=getattr(logging, args.log_level.upper()), format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    try:
        app = create_app(
            config=_config(args, run_jobs=not args.no_jobs, max_upload_bytes=int(args.max_upload_mb * (1 << 20)))
        )
    except (ValueError, OSError) as err:
        raise SystemExit(f"uav-tl: {err}") from None
    print(
        f"uav-tl: O-RAN RICs on http://{args.host}:{args.port} (OpenAPI: /openapi.json, docs: /docs)",
        file=sys.stderr,
        flush=True,
    )
    uvicorn.run(app, host=args.host, port=args.port, log_level=args.log_level, access_log=args.access_log)


def deploy(args) -> None:
    from uav_tl.oran.deploy import deploy as play
    from uav_tl.oran.errors import ORANError

    tl = dict(QUICK_TL) if args.quick else {}
    cl = dict(QUICK_CL) if args.quick else {}
    for key, value in (("episodes", args.episodes), ("max_wall_s", args.max_wall_s)):
        if value is not None:
            tl[key] = value
    for key, value in (
        ("rounds", args.cl_rounds),
        ("local_episodes", args.cl_local_episodes),
        ("eval_every", args.cl_eval_every),
    ):
        if value is not None:
            cl[key] = value
    tl.update(seed=args.seed, overrides=_overrides(args.set))
    cl.update(seed=args.seed, overrides=_overrides(args.cl_set))
    cl_job = None if args.no_cl else cl
    timeline = None
    try:
        if args.url:
            from uav_tl.oran.client import RICClient

            with RICClient(args.url, token=args.token or os.environ.get(TOKEN_ENV)) as ric:
                timeline = play(ric, args.city, tl, cl_job, follow=args.follow, where=f"RICs at {args.url}")
        else:
            from uav_tl.library import LibraryError
            from uav_tl.oran.service import ORAN

            try:
                ric = ORAN(_config(args))
            except (LibraryError, ValueError, OSError) as err:
                raise SystemExit(f"uav-tl: {err}") from None
            with ric:
                timeline = play(ric, args.city, tl, cl_job, follow=args.follow, where="RICs in process")
    except ORANError as err:
        raise SystemExit(f"uav-tl: {err}") from None
    if args.json and timeline is not None:
        with open(args.json, "w") as fh:
            json.dump(timeline, fh, indent=2, default=str)


def worker(args) -> None:
    from uav_tl.oran.non_rt import worker_main

    sys.exit(worker_main(args.job_id, args.attempt, args.state_dir, args.library))


def main(argv=None) -> None:
    load_plugins_or_exit()
    ap = _Parser(prog="python -m uav_tl.oran", description=__doc__.split("\n\n")[0])
    ap.add_argument("--version", action="version", version=version_line())
    sub = ap.add_subparsers(dest="command", required=True, metavar="{serve,deploy}")

    def common(p):
        p.add_argument(
            "--library", help="model library folder (default: $UAV_TL_LIBRARY or ~/.local/share/uav-tl/library)"
        )
        p.add_argument("--state-dir", help="jobs and A1 policies (default: <library>/oran)")
        p.add_argument("--token", help=f"write token (default: ${TOKEN_ENV})")
        p.add_argument("--budget-ms", type=float, default=10.0, help="decision budget of the Near-RT RIC (ms)")

    s = sub.add_parser("serve", help="run the Near-RT and Non-RT RICs (HTTP, OpenAPI)")
    common(s)
    s.add_argument("--host", default=DEFAULT_HOST, help=f"address to listen on (default {DEFAULT_HOST}, loopback only)")
    s.add_argument(
        "--port", type=_port, default=DEFAULT_PORT, help=f"0 to 65535, 0: any free port (default {DEFAULT_PORT})"
    )
    s.add_argument("--no-jobs", action="store_true", help="queue jobs without running them")
    s.add_argument("--max-upload-mb", type=float, default=64.0, help="largest library upload")
    s.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])
    s.add_argument("--access-log", action="store_true")
    s.set_defaults(func=serve)

    d = sub.add_parser("deploy", help="play a UAV entering a new city (features, decision, TL, dispatch, CL)")
    common(d)
    d.add_argument("--city", required=True, type=_builtin_city, help="a built-in city, e.g. ottawa")
    d.add_argument("--url", help="a running service (default: run the RICs in process)")
    d.add_argument(
        "--quick",
        action="store_true",
        help=f"bounded budgets: TL {QUICK_TL['episodes']} episodes / {QUICK_TL['max_wall_s']:g} s, "
        f"CL {QUICK_CL['rounds']} rounds (cl=quick; default: TL up to {BUDGETS['transfer']} episodes "
        f"(from scratch {BUDGETS['scratch']}), CL {CLConfig().rounds} rounds, the paper's)",
    )
    d.add_argument("--episodes", type=int, help="TL budget in episodes")
    d.add_argument("--max-wall-s", type=float, help="TL budget in seconds")
    d.add_argument("--cl-rounds", type=int)
    d.add_argument("--cl-local-episodes", type=int)
    d.add_argument("--cl-eval-every", type=int)
    d.add_argument("--no-cl", action="store_true", help="skip step 5 (the CL update of M_G)")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="TL ExperimentConfig override, e.g. --set train.num_envs=32 (repeatable)",
    )
    d.add_argument("--cl-set", action="append", default=[], metavar="KEY=VALUE", help="CLConfig override")
    d.add_argument("--follow", action="store_true", help="print the jobs' logs as they run")
    d.add_argument("--json", help="also write the timeline to this file")
    d.set_defaults(func=deploy)

    w = sub.add_parser("worker")  # internal: runs one job for the Non-RT RIC (left out of --help)
    sub._choices_actions = [a for a in sub._choices_actions if a.dest != "worker"]
    w.add_argument("job_id")
    w.add_argument("--attempt", type=int, required=True)
    w.add_argument("--state-dir", required=True)
    w.add_argument("--library", required=True)
    w.set_defaults(func=worker)

    args = ap.parse_args(argv)
    args.func(args)


if __name__ == "__main__":
    main()
