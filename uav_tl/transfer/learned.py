"""Similarity weights learned from the library's transfer history (beyond the paper).

Each transfer run in the history gives one sample: the five factor scores of its (source,
target) pair and its ratio T_adapt(transfer) / T_adapt(scratch) on that target (mean over the
scratch runs recorded for it; a run that never converged counts as its whole budget). The
weights are fitted so that a higher composite score predicts a lower ratio (Spearman rank
correlation, :func:`~uav_tl.transfer.similarity.fit_weights`).
"""

from __future__ import annotations

import statistics

import numpy as np

from uav_tl.cities import CityFeatures
from uav_tl.library import ModelStore
from uav_tl.transfer.similarity import Normalisers, SimilarityWeights, factor_scores, fit_weights


def transfer_samples(library: ModelStore) -> list[tuple[np.ndarray, float]]:
    history = library.history()
    scratch: dict[str, list[float]] = {}
    for h in history:
        if h.strategy == "scratch" and h.source_id is None:
            scratch.setdefault(h.target_city, []).append(_episodes(h))
    pairs = [
        h
        for h in history
        if h.source_id
        and h.extra.get("source_features")
        and h.extra.get("target_features")
        and h.target_city in scratch
    ]
    if not pairs:
        return []
    feats = {CityFeatures.from_dict(h.extra["source_features"]) for h in pairs} | {
        CityFeatures.from_dict(h.extra["target_features"]) for h in pairs
    }
    norms = Normalisers.from_features(sorted(feats, key=lambda f: f.as_vector().tolist()))
    samples = []
    for h in pairs:
        new = CityFeatures.from_dict(h.extra["target_features"])
        src = CityFeatures.from_dict(h.extra["source_features"])
        scores = factor_scores(new, [src], norms)[0]
        samples.append((scores, _episodes(h) / statistics.mean(scratch[h.target_city])))
    return samples


def _episodes(h) -> float:
    if h.t_adapt_episodes is not None:
        return float(h.t_adapt_episodes)
    return float(h.extra.get("budget_episodes") or 5000)


def learned_weights(library: ModelStore, seed: int = 0) -> SimilarityWeights:
    samples = transfer_samples(library)
    if len(samples) < 3:
        raise ValueError(
            f"strategy.learned_weights needs >= 3 transfer runs with a scratch baseline in the "
            f"library's history, found {len(samples)}; run transfers first or use hand-set weights"
        )
    weights, _ = fit_weights(samples, seed=seed)
    return weights
