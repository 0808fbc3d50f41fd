"""Does the twin err alike in different cities? A correction of the prior learnt in other cities.

What it compares, per task city (its shipped ray-traced map as the truth, the default analytic
prior the policy is shown), leaving that city out:
  * the prior as it is: corr(prior, truth), the mean |psi error|, and Dijkstra on it flown on the
    truth (G, the prior-truth gap);
  * the prior corrected by a model of the residual (truth - prior) fitted on the *other* task
    cities' whole maps (as if a library held each city's fully measured map): the same figures.
    Models: ``ridge`` (least squares on per-cell features and their squares) and ``mlp`` (two
    hidden layers of 64, Adam), over features an operator has for any city: the prior's psi and
    SINR, the prior smoothed at 25 and 50 m, the building height at the cell and around it, the
    distance to the nearest two sites and the elevation angle to the nearest;
  * per source city: the correction fitted on that one city alone (ridge), applied to the target
    (what a per-city library entry would carry): the best of them in hindsight, the one the paper's
    selection rule picks (the most similar city by its features), and the rank correlation of the
    features' similarity with the correlation each source's correction reaches;
  * optionally (``--mapping-seeds N``), T_adapt of the mapping learner (``agent=mapping``) in the
    city started from the prior and from the pooled-corrected prior, N seeds each, in the same run.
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


def smooth(a: np.ndarray, sigma_cells: float) -> np.ndarray:
    """A Gaussian blur of ``a`` (separable, edges renormalised)."""
    r = int(np.ceil(3 * sigma_cells))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma_cells) ** 2)
    out, norm = a.astype(np.float64), np.ones_like(a, dtype=np.float64)
    for axis in (0, 1):
        out = np.apply_along_axis(lambda v: np.convolve(v, k, mode="same"), axis, out)
        norm = np.apply_along_axis(lambda v: np.convolve(v, k, mode="same"), axis, norm)
    return out / norm


def cell_features(cm) -> np.ndarray:
    """[cells, F] features of every cell of a city map that an operator has without measuring."""
    prior, city = cm.prior, cm.city
    cell = prior.cell_size
    psi = prior.psi
    sinr = np.clip(prior.sinr_db, -20.0, 40.0) / 20.0
    h = city.heights / max(city.altitude, 1.0)
    ny, nx = psi.shape
    ys, xs = np.mgrid[0:ny, 0:nx]
    px, py = prior.origin[0] + (xs + 0.5) * cell, prior.origin[1] + (ys + 0.5) * cell
    st = np.asarray(prior.stations, dtype=np.float64).reshape(-1, 3)
    d = np.sqrt((px[..., None] - st[:, 0]) ** 2 + (py[..., None] - st[:, 1]) ** 2)
    d.sort(axis=-1)
    d1, d2 = d[..., 0], d[..., 1] if d.shape[-1] > 1 else d[..., 0]
    elev = np.arctan2(city.altitude - st[:, 2].mean(), np.maximum(d1, 1.0))
    feats = [
        psi,
        sinr,
        smooth(psi, 25.0 / cell),
        smooth(psi, 50.0 / cell),
        h,
        smooth(h, 25.0 / cell),
        smooth((city.heights > 0).astype(float), 25.0 / cell),
        d1 / 500.0,
        d2 / 500.0,
        elev,
    ]
    return np.stack([f.reshape(-1) for f in feats], -1)


class Ridge:
    def __init__(self, lam: float = 1e-2):
        self.lam = lam

    @staticmethod
    def design(x: np.ndarray) -> np.ndarray:
        return np.concatenate([np.ones((len(x), 1)), x, x**2], -1)

    def fit(self, x: np.ndarray, y: np.ndarray) -> "Ridge":
        a = self.design(x)
        self.mu, self.sd = a.mean(0), a.std(0) + 1e-9
        self.mu[0], self.sd[0] = 0.0, 1.0
        z = (a - self.mu) / self.sd
        self.w = np.linalg.solve(z.T @ z + self.lam * len(z) * np.eye(z.shape[1]), z.T @ y)
        return self

    def predict(self, x: np.ndarray) -> np.ndarray:
        return ((self.design(x) - self.mu) / self.sd) @ self.w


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


def mapping_t_adapt(cm, seed: int, max_wall_s: float) -> int | None:
    """T_adapt of agent=mapping on env=twin in ``cm`` (its prior as given), one seed."""
    from uav_tl.agent.config import mapping_agent
    from uav_tl.env.config import twin_world
    from uav_tl.training import Experiment
    from uav_tl.transfer import ExperimentConfig

    cfg = ExperimentConfig()
    cfg.city.name, cfg.city.source = cm.city.name, "builtin"
    cfg.env, cfg.agent, cfg.seed = twin_world(), mapping_agent(), seed
    cfg.train.progress, cfg.train.max_wall_s, cfg.train.max_episodes = False, max_wall_s, 100_000
    cfg.logger.backends = ["csv"]
    cfg.library.register, cfg.library.history = "none", False  # a probe: nothing filed, no library opened
    with tempfile.TemporaryDirectory() as run_dir:
        res = Experiment(cfg, run_dir, city_map=cm).run()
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
            fix = corrected(cm.prior, MODELS[model]().fit(xs, ys).predict(x))
            row[f"corr_{model}"] = corr(fix.psi, truth)
            row[f"mae_{model}"] = float(np.abs(truth - fix.psi).mean())
            row[f"dijkstra_{model}"] = planner_on(cm, fix)
            if model == models[0]:
                pooled = fix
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
            fixed = [
                mapping_t_adapt(dataclasses.replace(cm, prior=pooled), s, args.max_wall_s)
                for s in range(args.mapping_seeds)
            ]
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
