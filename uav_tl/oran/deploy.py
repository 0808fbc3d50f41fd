"""The deployment scenario of the paper (docs/method.md §6): a UAV enters a new city.

    (1) the UAV reports the city's features -> (2) the Near-RT RIC decides its starting model
    -> (3) the TL rApp fine-tunes it in a job -> (4) the fine-tuned model is dispatched to the UAV
    -> (5) the CL rApp folds it into M_G.

:func:`deploy` runs it against the in-process :class:`~uav_tl.oran.service.ORAN` or a
:class:`~uav_tl.oran.client.RICClient` (same method names) and prints a timeline: one line per
step with its wall-clock latency seen by the UAV, and the decision's scores.
"""

from __future__ import annotations

import hashlib
import time
from typing import Callable, Optional

import safetensors.torch

from uav_tl.agent.network import DuelingQ, build_network, describe_signature
from uav_tl.cities.catalog import CityConfig, build_city
from uav_tl.cities.city import CityError
from uav_tl.library import LibraryError
from uav_tl.library.store import check_weights
from uav_tl.oran.errors import ORANError
from uav_tl.transfer.similarity import FACTORS


def _ms(seconds: float) -> str:
    return f"{seconds * 1e3:8.2f} ms" if seconds < 10 else f"{seconds:8.1f} s "


def _num(x) -> str:
    return "n/a" if x is None else f"{x:.3f}"


def _features_line(f: dict) -> str:
    return (
        f"area {f['area_m2']:,.0f} m2, coverage {f['coverage']:.3f}, mean height {f['mean_height']:.1f} m, "
        f"max {f['max_height']:.1f} m, {int(f['n_stations'])} stations, UAV at {f['uav_altitude']:.0f} m"
    )


def _model(m: Optional[dict]) -> str:
    if m is None:
        return "no model (train from scratch)"
    return f"{'M_G' if m['kind'] == 'fallback' else m['city']} v{m['version']} ({m['id'][:8]})"


def _wait(ric, job: dict, follow: bool, out: Callable[[str], None], poll_s: float = 1.0) -> dict:
    seen = 0
    while True:
        job = ric.job(job["id"])
        if follow:
            lines = job["log"].splitlines()
            for line in lines[seen:]:
                out(f"      | {line}")
            seen = len(lines)
        if job["state"] in ("done", "failed"):
            return job
        time.sleep(poll_s)


def verify_weights(data: bytes, sha256: str, network: dict) -> str:
    """Check dispatched bytes as the UAV would: sha256, safetensors, and a strict load into its Q-network
    (or its mapping learner's correction model)."""
    if hashlib.sha256(data).hexdigest() != sha256:
        raise ORANError("the dispatched weights do not match their sha256")
    tensors = safetensors.torch.load(data)
    if network:
        try:
            check_weights(network, tensors)  # one line, where a strict load would list every tensor
        except LibraryError as err:
            raise ORANError(f"the dispatched {str(err).removeprefix('the ')}") from None
        net = build_network(network)
        net.load_state_dict(tensors, strict=True)
        model = "Q-network" if isinstance(net, DuelingQ) else "model"  # twin_correction: the mapping learner's
        return f"verified; loads into the {model} {describe_signature(network)}"
    return f"verified; {len(tensors)} tensors"


def deploy(
    ric,
    city: str,
    tl: dict,
    cl: Optional[dict],
    follow: bool = False,
    top_k: int = 10,
    out: Callable[[str], None] = print,
    where: str = "",
) -> dict:
    """Play the scenario; returns the timeline as a dict. Raises ORANError when a step fails."""
    health = ric.health()
    if health["models"] == 0:
        raise ORANError(
            f"the model library at {health['library']} is empty; build it with "
            "`python -m uav_tl.build_library` (or pass --library DIR)"
        )
    timeline: dict = {"city": city, "steps": []}
    t_start = time.perf_counter()
    out(
        f"uav-tl deploy: a UAV enters {city} ({where or 'RICs'}; library {health['library']}, "
        f"{health['models']} models)"
    )
    out(f"{'step':<26}{'latency':>11}  detail")

    def step(name: str, seconds: float, detail: str, **data) -> None:
        out(f"{name:<26}{_ms(seconds)}  {detail}")
        timeline["steps"].append({"step": name, "latency_s": seconds, "detail": detail, **data})

    # 1. the UAV measures and reports its city's features
    t0 = time.perf_counter()
    try:
        features = build_city(CityConfig(name=city, source="builtin")).features().as_dict()
    except CityError as err:
        raise ORANError(str(err)) from None
    step("1 features reported", time.perf_counter() - t0, _features_line(features), features=features)

    # 2. the Near-RT RIC's similarity and selection xApps decide
    t0 = time.perf_counter()
    d = ric.decide(city, features, top_k=top_k)
    rtt = time.perf_counter() - t0
    if d["outcome"] == "selected":
        why = f"selected: score {d['best_score']:.3f} >= tau {d['tau']:g}"
    elif d["best_score"] is None:
        why = f"{d['outcome']}: no candidate to select"
    else:
        why = f"{d['outcome']}: best score {d['best_score']:.3f} < tau {d['tau']:g}"
    budget = "within" if d["within_budget"] else "OVER"
    step(
        "2 selection decision",
        rtt,
        f"{_model(d['model'])} ({why}); xApps {d['latency_ms']:.3f} ms, {budget} the {d['budget_ms']:g} ms budget",
        decision=d,
    )
    w = " ".join(f"{k} {v:.2f}" for k, v in d["weights"].items())
    policy = f"A1 instance {d['policy_instance_id']!r}" if d["policy_instance_id"] else "default policy"
    out(
        f"      policy: {policy}: tau {d['tau']:g}, {d['weights_mode']} weights ({w}), fallback {d['fallback_rule']}, "
        f"{d['selectable']} models; {d['n_candidates']} candidate(s)"
    )
    short = {"uav_altitude": "uav_alt", "map_size": "map_size"}
    out("      " + f"{'candidate':<20}{'score':>7}" + "".join(f"{short.get(k, k):>10}" for k in FACTORS))
    for s in d["scores"]:
        out("      " + f"{s['city']:<20}{s['score']:>7.3f}" + "".join(f"{s['factors'][k]:>10.3f}" for k in FACTORS))

    # 3. the TL rApp fine-tunes the decided model in the new city
    t0 = time.perf_counter()
    job = ric.submit_tl(city=city, decision_id=d["decision_id"], **tl)
    job = _wait(ric, job, follow, out)
    if job["state"] != "done":
        step(f"3 TL job {job['id'][:8]}", time.perf_counter() - t0, f"failed: {job['error']}", job=job["id"])
        raise ORANError(f"TL job {job['id']} failed: {job['error']}")
    r = job["result"]
    conv = (
        f"T_adapt {r['t_adapt_episodes']} episodes (converged)"
        if r["converged"]
        else f"did not converge (T_adapt > {r['episodes']} episodes)"
    )
    succ = (
        ""
        if r["final_success"] is None
        else f", final success {_num(r['final_success'])}, regret {_num(r['final_regret'])}"
    )
    made = r["model"]
    step(
        f"3 TL job {job['id'][:8]}",
        time.perf_counter() - t0,
        f"done (attempt {job['attempts']}): from {_model(d['model'])}, {conv}, {r['episodes']} episodes run{succ} "
        f"-> stored as {_model(made) if made else 'nothing'}",
        job=job["id"],
        result=r,
    )

    # 4. the fine-tuned model is dispatched to the UAV
    t0 = time.perf_counter()
    sent = ric.model_weights(made["id"])
    latency = time.perf_counter() - t0
    check = verify_weights(sent.data, sent.sha256, sent.model.get("network") or {})
    step(
        "4 model dispatched",
        latency,
        f"{_model(sent.model)}: {len(sent.data):,} bytes, sha256 {sent.sha256[:12]}... {check}",
        model=sent.model,
        bytes=len(sent.data),
        sha256=sent.sha256,
    )

    # 5. the CL rApp folds the new model into M_G
    if cl is not None:
        t0 = time.perf_counter()
        job = ric.submit_cl(city=city, **cl)
        job = _wait(ric, job, follow, out)
        if job["state"] != "done":
            step(f"5 CL job {job['id'][:8]}", time.perf_counter() - t0, f"failed: {job['error']}", job=job["id"])
            raise ORANError(f"CL job {job['id']} failed: {job['error']}")
        r = job["result"]
        before = f"v{r['previous']['version']}" if r["previous"] else "?"
        step(
            f"5 CL job {job['id'][:8]}",
            time.perf_counter() - t0,
            f"done: M_G {before} -> v{r['model']['version']} (+{city}; similarity {r['similarity']:.3f}, "
            f"w0 {r['w0']:.3f}), {r['rounds']} rounds; M_G success {_num(r['mg_city_success'])} in its city, "
            f"{_num(r['new_city_success'])} in {city}",
            job=job["id"],
            result=r,
        )
    total = time.perf_counter() - t_start
    out(f"{'total':<26}{_ms(total)}")
    timeline["total_s"] = total
    return timeline
