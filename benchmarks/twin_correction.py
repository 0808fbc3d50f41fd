"""Does the twin err alike in different cities? A correction of the prior learnt in other cities.

What it compares, per task city (its shipped ray-traced map as the truth, the default analytic
prior the policy is shown), leaving that city out:
  * the prior as it is: corr(prior, truth), the mean |psi error|, and Dijkstra on it flown on the
    truth (G, the prior-truth gap);
  * the prior corrected by a model of the residual (truth - prior) fitted on the *other* task
    cities' whole maps (as if a library held each city's fully measured map): the same figures.
    Models: ``ridge``, the mapping learner's own correction model (``uav_tl.agent.correction``:
    ridge regression on per-cell features and their squares) and ``mlp`` (two hidden layers of 64,
    Adam), over the library's features (``uav_tl.agent.correction.FEATURES``: the prior's psi and
    SINR, the prior smoothed at 25 and 50 m, the building height at the cell and around it, the
    nearness of the two nearest sites and the elevation angle to the nearest);
  * per source city: the correction fitted on that one city alone (ridge), applied to the target
    (what a per-city library entry would carry): the best of them in hindsight, the one the paper's
    selection rule picks (the most similar city by its features), and the rank correlation of the
    features' similarity with the correlation each source's correction reaches;
  * optionally (``--mapping-seeds N``), T_adapt of the mapping learner (``agent=mapping``) in the
    city from scratch and started from the pooled ridge correction (loaded as the run's start model,
    as a transfer would; the learner refits it on what it measures), N seeds each, in the same run.
A corrected prior that a planner still fails on means the correction is no shortcut; one that
shortens the mapping learner's T_adapt is something a transferred model could carry.

    python benchmarks/twin_correction.py                       # every task city, ridge and mlp
    python benchmarks/twin_correction.py --mapping-seeds 3     # ... and the mapping learner's T_adapt

Last line: one JSON object with ``per_city`` entries and the medians over the cities of the
correlations (``median_corr_prior``, ``median_corr_<model>``), of Dijkstra's G on each, and, with
``--mapping-seeds``, ``median_t_adapt_ratio_corrected_vs_prior``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import tempfile
import time
import warnings

import numpy as np
from scipy.stats import spearmanr


class Ridge:
    """The library's correction model (``uav_tl.agent.correction``: ridge on the features and their
    squares, fixed scales), fitted on whole maps."""

    def fit(self, x: np.ndarray, y: np.ndarray) -> "Ridge":
        from uav_tl.agent.config import AgentConfig
        from uav_tl.agent.correction import fit_correction

        self.w = fit_correction(x, y, np.zeros(1 + 2 * x.shape[1]), AgentConfig().map_ridge)
        return self

    def predict(self, x: np.ndarray) -> np.ndarray:
        from uav_tl.agent.correction import design

        return design(x) @ self.w


def cell_features(cm) -> np.ndarray:
    from uav_tl.agent.correction import cell_features as features

    return features(cm.prior, cm.heights)


class MLP:
    def __init__(self, steps: int = 3000, seed: int = 0):
        self.steps, self.seed = steps, seed

    def fit(self, x: np.ndarray, y: np.ndarray) -> "MLP":
        import torch

        g = torch.Generator().manual_seed(self.seed)
        torch.manual_seed(self.seed)
        self.mu, self.sd = x.mean(0), x.std(0) + 1e-9
        xt = torch.as_tensor((x - self.mu) / self.sd, dtype=torch.float32)
        yt = torch.as_tensor(y, dtype=torch.float32)
        self.net = torch.nn.Sequential(
            torch.nn.Linear(x.shape[1], 64),
            torch.nn.ReLU(),
            torch.nn.Linear(64, 64),
            torch.nn.ReLU(),
            torch.nn.Linear(64, 1),
        )
        opt = torch.optim.Adam(self.net.parameters(), lr=1e-3, weight_decay=1e-5)
        for _ in range(self.steps):
            idx = torch.randint(0, len(xt), (512,), generator=g)
            loss = torch.nn.functional.mse_loss(self.net(xt[idx]).squeeze(-1), yt[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
        return self

    def predict(self, x: np.ndarray) -> np.ndarray:
        import torch

        with torch.no_grad():
            return self.net(torch.as_tensor((x - self.mu) / self.sd, dtype=torch.float32)).squeeze(-1).numpy()


MODELS = {"ridge": Ridge, "mlp": MLP}


def corrected(prior, residual: np.ndarray):
    """The prior with ``residual`` added to its psi (clipped to [0, 1])."""
    psi = np.clip(prior.psi + residual.reshape(prior.psi.shape), 0.0, 1.0)
    return dataclasses.replace(prior, psi=psi)


def planner_on(cm, shown) -> dict:
    """Dijkstra on ``shown`` flown on the truth: G, success, the prior-truth gap."""
    from uav_tl.env import WorldConfig
    from uav_tl.training.evaluation import EvalConfig, prior_planner_report

    rep = prior_planner_report(
        cm.radio_map,
        shown,
        WorldConfig(),
        cm.launch_area,
        cm.target_area,
        EvalConfig(),
        lookahead=(),
        replan_lengths_m=(),
    )
    d = rep["policies"]["dijkstra_prior"]
    return {"G": d["gain_share"], "success": d["success_rate"], "passes": d["passes"], "gap": rep["prior_truth_gap"]}


def corr(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.corrcoef(a.reshape(-1), b.reshape(-1))[0, 1])


def mapping_t_adapt(cm, seed: int, max_wall_s: float, start=None) -> int | None:
    """T_adapt of agent=mapping on env=twin in ``cm`` (its prior as given), one seed; ``start``: the
    correction weights it starts from (None: none), loaded as a transfer strategy would."""
    import torch

    from uav_tl.config import compose_experiment
    from uav_tl.training import Experiment

    cfg = compose_experiment(["+strategy=scratch", "env=twin", "agent=mapping", f"city={cm.city.name}"])
    cfg.seed = seed
    cfg.train.progress, cfg.train.max_wall_s, cfg.train.max_episodes = False, max_wall_s, 100_000
    cfg.logger.backends = ["csv"]
    cfg.library.register, cfg.library.history = "none", False  # a probe: nothing filed, no library opened
    weights = None if start is None else {"weight": torch.as_tensor(start, dtype=torch.float32)}
    with tempfile.TemporaryDirectory() as run_dir:
        res = Experiment(cfg, run_dir, city_map=cm, init_weights=weights, init_label="the pooled correction").run()
    return res["t_adapt_episodes"]


def main(argv=None) -> dict:
    from uav_tl.cities.catalog import CityConfig, task_city_names
    from uav_tl.radio import RadioConfig, city_map_for
    from uav_tl.transfer.similarity import similarity

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cities", default=",".join(task_city_names()))
    ap.add_argument("--models", default="ridge,mlp")
    ap.add_argument("--mapping-seeds", type=int, default=0)
    ap.add_argument("--max-wall-s", type=float, default=300.0)
    ap.add_argument("--sample", type=int, default=20_000, help="cells per training city")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    names, models = args.cities.split(","), args.models.split(",")
    if args.mapping_seeds and "ridge" not in models:
        ap.error("--mapping-seeds starts the learner from the ridge correction: keep ridge in --models")
    t0 = time.perf_counter()
    maps, data = {}, {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for n in names:
            cm = maps[n] = city_map_for(CityConfig(name=n, source="builtin"), RadioConfig(), "analytic")
            x, y = cell_features(cm), (cm.radio_map.psi - cm.prior.psi).reshape(-1)
            rng = np.random.default_rng(0)
            keep = rng.choice(len(x), min(args.sample, len(x)), replace=False)
            data[n] = (x, y, keep)
    per_city = {}
    for n in names:
        cm, (x, y, _) = maps[n], data[n]
        truth = cm.radio_map.psi
        row = {
            "corr_prior": corr(cm.prior.psi, truth),
            "mae_prior": float(np.abs(y).mean()),
            "dijkstra_prior": planner_on(cm, cm.prior),
        }
        others = [m for m in names if m != n]
        for model in models:
            xs = np.concatenate([data[m][0][data[m][2]] for m in others])
            ys = np.concatenate([data[m][1][data[m][2]] for m in others])
            fitted = MODELS[model]().fit(xs, ys)
            fix = corrected(cm.prior, fitted.predict(x))
            row[f"corr_{model}"] = corr(fix.psi, truth)
            row[f"mae_{model}"] = float(np.abs(truth - fix.psi).mean())
            row[f"dijkstra_{model}"] = planner_on(cm, fix)
            if model == "ridge":
                pooled = fitted.w
        singles = {}
        for m in others:  # one source city's correction (ridge), as a per-city library entry would carry it
            fit = Ridge().fit(data[m][0][data[m][2]], data[m][1][data[m][2]])
            singles[m] = corr(corrected(cm.prior, fit.predict(x)).psi, truth)
        best = max(singles, key=singles.get)  # in hindsight: an upper bound for any selection rule
        sim = similarity(cm.city.features(), [maps[m].city.features() for m in others])
        chosen = others[int(np.argmax(sim))]  # the paper's rule: the most similar city by features
        row["corr_single_source"] = singles
        row["best_single_source"], row["corr_best_single_source"] = best, singles[best]
        row["selected_source"], row["corr_selected_source"] = chosen, singles[chosen]
        row["rank_corr_similarity_vs_corr"] = float(spearmanr(sim, [singles[m] for m in others])[0])
        if args.mapping_seeds:
            base = [mapping_t_adapt(cm, s, args.max_wall_s) for s in range(args.mapping_seeds)]
            fixed = [mapping_t_adapt(cm, s, args.max_wall_s, start=pooled) for s in range(args.mapping_seeds)]
            row["t_adapt_prior"], row["t_adapt_corrected"] = base, fixed
            ok = [b for b in base if b] and [f for f in fixed if f]
            row["t_adapt_ratio"] = (
                statistics.median(f for f in fixed if f) / statistics.median(b for b in base if b) if ok else None
            )
        per_city[n] = row
        print(
            f"{n:18s} corr prior {row['corr_prior']:+.2f} "
            + " ".join(f"{m} {row[f'corr_{m}']:+.2f}" for m in models)
            + f" best single {best} {singles[best]:+.2f} selected {chosen} {singles[chosen]:+.2f}; "
            + f"Dijkstra G prior {row['dijkstra_prior']['G']:+.2f} "
            + " ".join(f"{m} {row[f'dijkstra_{m}']['G']:+.2f}" for m in models)
            + (
                f"; T_adapt prior {row['t_adapt_prior']} corrected {row['t_adapt_corrected']}"
                if args.mapping_seeds
                else ""
            ),
            flush=True,
        )
    med = lambda k: statistics.median(r[k] for r in per_city.values())  # noqa: E731
    summary = {
        "n_cities": len(per_city),
        "median_corr_prior": med("corr_prior"),
        **{f"median_corr_{m}": med(f"corr_{m}") for m in models},
        "median_corr_best_single_source": med("corr_best_single_source"),
        "median_corr_selected_source": med("corr_selected_source"),
        "median_rank_corr_similarity_vs_corr": med("rank_corr_similarity_vs_corr"),
        "median_dijkstra_G_prior": statistics.median(r["dijkstra_prior"]["G"] for r in per_city.values()),
        **{
            f"median_dijkstra_G_{m}": statistics.median(r[f"dijkstra_{m}"]["G"] for r in per_city.values())
            for m in models
        },
        "dijkstra_passing": sorted(
            f"{n}:{k}" for n, r in per_city.items() for k in ["prior", *models] if r[f"dijkstra_{k}"]["passes"]
        ),
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    if args.mapping_seeds:
        ratios = [r["t_adapt_ratio"] for r in per_city.values() if r["t_adapt_ratio"] is not None]
        summary["median_t_adapt_ratio_corrected_vs_prior"] = statistics.median(ratios) if ratios else None
    out = {**summary, "per_city": per_city}
    if args.out:
        with open(args.out, "w") as f:
            json.dump(out, f, indent=2)
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
