"""Does the twin task need learning? Every no-learning baseline against the criterion, on the truth.

What it compares, per built-in task city (its shipped ray-traced map as the truth, the prior the
policy is shown, ``--prior``, default ``analytic``: the operator's planning model with its site
database's errors; the city's 256 evaluation pairs; the default world and criterion):
  * the prior against the truth: corr(psi prior, psi truth), the outage share of each;
  * the four map-blind policies (axis-greedy, x-then-y, y-then-x, random staircase over 3 seeds);
  * planners over what the policy is shown, flown and scored on the truth: Dijkstra on the prior,
    k-step lookahead on the prior for k = 1..6, the crop planner on a 15 x 15 crop of the prior, and
    replanning every step on the prior corrected by the UAV's measurements so far (a 50 m kernel,
    and one bias over the whole map);
  * "always the same model": one correction of the prior (the mapping learner's model of where the
    prior errs, ``uav_tl.agent.correction``) fitted on the *whole* maps of every city flown here,
    the city itself included, so no model a library could hold fits better, flown with no learning:
    Dijkstra, the crop planner and replanning with the measurements on the prior it corrects
    (``same_model_*``; ``--no-same-model`` leaves them out);
  * the truth's optimum (Dijkstra on the truth), which must pass;
  * the prior-truth gap: the mean cost, flown on the truth, of Dijkstra's route on the prior over
    the truth's optimum: what learning has to win back.
A baseline that meets the criterion (success >= 0.95, G >= 0.5) in a city means the criterion does
not measure learning there.

    python benchmarks/baselines.py                          # every built-in task city
    python benchmarks/baselines.py --cities york,etoile --out /tmp/baselines.json
    python benchmarks/baselines.py --cities etoile,munich,florence --tilt-bias-deg 0 --azimuth-deg 0
                                                            # the analytic prior without database errors
    python benchmarks/baselines.py --prior raytraced --no-same-model --out baselines_raytraced.json
                                                            # the ray-traced digital twin (docs/twin-raytraced.md)

Per city it also records how the prior was made: ``prior_build_s`` (the seconds it took to make,
when made in this run; else the recorded tracing time of the cached map, ``prior_from`` says which),
``prior_no_ray_fraction`` (ray-traced priors: the share of station-cell pairs no ray reached) and,
for the ray-traced twin, what its errors changed (``prior_twin``).

Last line: one JSON object with ``per_city`` entries and the top-level figures
``baselines_passing`` (how many (city, no-learning baseline) pairs meet the criterion; must be 0)
with their list ``baselines_passing_pairs``, ``optimum_failing`` (must be 0),
``min_prior_truth_gap`` (must be >= 1.05), ``max_baseline_G`` and ``min_corr_prior_truth`` /
``max_corr_prior_truth``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
import warnings


def city_map(name: str, prior: str = "analytic", radio=None):
    from uav_tl.cities.catalog import CityConfig
    from uav_tl.radio import RadioConfig, city_map_for

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return city_map_for(CityConfig(name=name, source="builtin"), radio or RadioConfig(), prior)


def same_model(names: list[str], prior: str, radio):
    """The strongest "always the same model": one correction fitted on every city's whole map."""
    from uav_tl.agent.config import AgentConfig
    from uav_tl.agent.correction import fit_on_maps

    maps = (city_map(n, prior, radio) for n in names)
    return fit_on_maps(
        ((cm.prior, cm.heights, cm.radio_map) for cm in maps),
        AgentConfig().map_ridge,
    )


def city_baselines(name: str, prior: str = "analytic", radio=None, same_weights=None) -> dict:
    """Every no-learning baseline of one built-in city on the twin task (see the module's docstring);
    ``radio``: a :class:`~uav_tl.radio.RadioConfig` (its ``prior_errors``: the site database's errors);
    ``same_weights``: the "always the same model" correction (:func:`same_model`; None: left out)."""
    from uav_tl.env import WorldConfig
    from uav_tl.training.evaluation import EvalConfig, prior_planner_report, same_model_report, task_report

    t0 = time.perf_counter()
    cm = city_map(name, prior, radio)
    made_s = time.perf_counter() - t0
    gm_info = cm.prior.extra.get("gain_map", {}) if cm.prior is not None else {}
    made_now = gm_info.get("origin") in ("traced now", "computed now")
    world = WorldConfig()
    task = task_report(cm.radio_map, world, cm.launch_area, cm.target_area, EvalConfig())
    twin = prior_planner_report(cm.radio_map, cm.prior, world, cm.launch_area, cm.target_area, EvalConfig())
    policies = {k: v for k, v in task["policies"].items() if k != "optimum"}
    policies.update(twin["policies"])
    if same_weights is not None:
        same = same_model_report(
            cm.radio_map, cm.prior, cm.heights, same_weights, world, cm.launch_area, cm.target_area, EvalConfig()
        )
        policies.update(same["policies"])
    return {
        **({"corr_same_model_truth": same["corr_same_model_truth"]} if same_weights is not None else {}),
        "channel_model": cm.radio_map.provenance.channel_model,
        "prior": prior,
        "prior_from": gm_info.get("origin"),
        "prior_build_s": round(made_s if made_now or "seconds" not in gm_info else float(gm_info["seconds"]), 1),
        "prior_no_ray_fraction": cm.prior.extra.get("no_ray_fraction") if cm.prior is not None else None,
        **({"prior_twin": gm_info["twin"]} if "twin" in gm_info else {}),
        **{k: twin[k] for k in ("corr_prior_truth", "outage_share_truth", "outage_share_prior", "mean_abs_psi_error")},
        "map_gap": task["map_gap"],
        "prior_truth_gap": twin["prior_truth_gap"],
        "optimum": task["policies"]["optimum"],
        "baselines": policies,
        "best_baseline": max(policies, key=lambda k: policies[k]["gain_share"]),
        "best_baseline_G": max(v["gain_share"] for v in policies.values()),
        "baselines_passing": sorted(k for k, v in policies.items() if v["passes"]),
    }


def main(argv=None) -> dict:
    from uav_tl.cities.catalog import task_city_names
    from uav_tl.radio import RadioConfig
    from uav_tl.registry import load_plugins

    load_plugins()  # a prior of one's own (--prior), registered by a plugin (docs/extending.md)
    errors = RadioConfig().prior_errors
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cities", default=",".join(task_city_names()))
    ap.add_argument("--prior", default="analytic", help="the prior the policy is shown (env.prior)")
    ap.add_argument("--azimuth-deg", type=float, default=errors.azimuth_deg, help="radio.prior_errors.azimuth_deg")
    ap.add_argument(
        "--tilt-bias-deg", type=float, default=errors.tilt_bias_deg, help="radio.prior_errors.tilt_bias_deg"
    )
    ap.add_argument("--tilt-deg", type=float, default=errors.tilt_deg, help="radio.prior_errors.tilt_deg")
    ap.add_argument("--out", default=None, help="also write the JSON here")
    ap.add_argument("--no-same-model", action="store_true", help='leave out "always the same model"')
    args = ap.parse_args(argv)
    radio = RadioConfig()
    radio.prior_errors.azimuth_deg, radio.prior_errors.tilt_bias_deg = args.azimuth_deg, args.tilt_bias_deg
    radio.prior_errors.tilt_deg = args.tilt_deg

    per_city, t0 = {}, time.perf_counter()
    names = args.cities.split(",")
    weights = None if args.no_same_model else same_model(names, args.prior, radio)
    for name in names:
        rep = per_city[name] = city_baselines(name, args.prior, radio, weights)
        print(
            f"{name:18s} prior {rep['prior_build_s']:.0f} s ({rep['prior_from']})"
            f"  corr {rep['corr_prior_truth']:+.2f}  outage truth {rep['outage_share_truth']:.2f} prior "
            f"{rep['outage_share_prior']:.2f}  prior/truth gap {rep['prior_truth_gap']:.3f}  best baseline "
            f"{rep['best_baseline']} G {rep['best_baseline_G']:+.2f}  passing {rep['baselines_passing'] or 'none'}"
            f"  optimum {'passes' if rep['optimum']['passes'] else 'FAILS'}",
            flush=True,
        )
    pairs = [[c, b] for c, r in per_city.items() for b in r["baselines_passing"]]
    corrs = [r["corr_prior_truth"] for r in per_city.values()]
    summary = {
        "prior": args.prior,
        "prior_errors": {
            "azimuth_deg": args.azimuth_deg,
            "tilt_bias_deg": args.tilt_bias_deg,
            "tilt_deg": args.tilt_deg,
        },
        **({"twin_errors": dataclasses.asdict(radio.twin_errors)} if args.prior == "raytraced" else {}),
        "n_cities": len(per_city),
        "baselines_passing": len(pairs),
        "baselines_passing_pairs": pairs,
        "optimum_failing": sum(not r["optimum"]["passes"] for r in per_city.values()),
        "min_prior_truth_gap": min(r["prior_truth_gap"] for r in per_city.values()),
        "max_baseline_G": max(r["best_baseline_G"] for r in per_city.values()),
        "min_corr_prior_truth": min(corrs),
        "max_corr_prior_truth": max(corrs),
        "wall_s": round(time.perf_counter() - t0, 1),
        "per_city": per_city,
    }
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(summary, fh, indent=2)
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
