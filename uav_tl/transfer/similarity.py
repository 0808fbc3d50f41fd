"""City similarity and model selection (docs/method.md §4.2-4.3), plus weights learned from transfer outcomes.

Factors in [0, 1] (FACTORS order): height 1 - |dH| / H_max (H = mean building height), coverage
1 - |dC| (C a fraction), uav_altitude 1 - |dh| / h_max, map_size 1 - |dA| / A_max, stations
1 - |dN| / N_max. H_max, h_max and A_max are the largest observed differences, N_max the most
stations in any city. By default they are measured over the library *plus the new city*, so each
factor lies in [0, 1] (clipped anyway, e.g. for precomputed normalisers); scores of old pairs thus
move when a new city widens a range. Max building height is not a factor (the paper omits it).

The composite is S = sum_k w_k S_k / sum_k w_k, in [0, 1] for any weights; with weights summing
to 1 it is the paper's S = sum_k w_k S_k.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from operator import attrgetter

import numpy as np

from uav_tl.cities.features import FEATURE_NAMES, CityFeatures

FACTORS = ("height", "coverage", "uav_altitude", "map_size", "stations")
# columns of the feature matrix (FEATURE_NAMES order) that each factor compares, in FACTORS order
_COLS = np.array([FEATURE_NAMES.index(k) for k in ("mean_height", "coverage", "uav_altitude", "area_m2", "n_stations")])
_EPS = 1e-12  # stands in for a zero normaliser: a zero difference scores 1, any other about 0
_features_of = attrgetter(*FEATURE_NAMES)

Library = Sequence[CityFeatures] | np.ndarray


@dataclass(frozen=True)
class SimilarityWeights:
    """Weights w_k of the five factors. The paper does not publish its weights: equal weights are
    our default."""

    height: float = 0.2
    coverage: float = 0.2
    uav_altitude: float = 0.2
    map_size: float = 0.2
    stations: float = 0.2

    def __post_init__(self) -> None:
        w = self.as_array()
        if not np.all((w >= 0) & (w <= 1)):
            raise ValueError(f"similarity weights must each lie in [0, 1], got {dict(zip(FACTORS, w.tolist()))}")
        if not w.any():
            raise ValueError("similarity weights must not all be zero")

    def as_array(self) -> np.ndarray:
        return np.array([self.height, self.coverage, self.uav_altitude, self.map_size, self.stations], dtype=np.float64)

    def normalised(self) -> SimilarityWeights:
        w = self.as_array()
        return SimilarityWeights(*map(float, w / w.sum()))


def feature_matrix(features: Library) -> np.ndarray:
    """[n, 6] float64 matrix of features (columns in FEATURE_NAMES order); arrays pass through."""
    if isinstance(features, np.ndarray):
        m = np.asarray(features, dtype=np.float64)
    else:
        m = np.array([_features_of(f) for f in features], dtype=np.float64).reshape(-1, len(FEATURE_NAMES))
    if m.ndim != 2 or m.shape[1] != len(FEATURE_NAMES):
        raise ValueError(f"a feature matrix must be [n, {len(FEATURE_NAMES)}], got shape {m.shape}")
    return m


def _vector(city: CityFeatures | np.ndarray) -> np.ndarray:
    x = city.as_vector() if isinstance(city, CityFeatures) else np.asarray(city, dtype=np.float64).reshape(-1)
    if x.shape != (len(FEATURE_NAMES),):
        raise ValueError(f"a city's feature vector must have {len(FEATURE_NAMES)} entries, got shape {x.shape}")
    return x


@dataclass(frozen=True)
class Normalisers:
    """Denominators of the factors: h_max = largest mean-height difference (the paper's H_max),
    a_max = largest map-area difference, alt_max = largest UAV-altitude difference (the paper's h_max),
    n_max = most stations in any city. Coverage needs none (it is a fraction)."""

    h_max: float
    a_max: float
    alt_max: float
    n_max: float

    @classmethod
    def from_features(cls, features: Library) -> Normalisers:
        rows = feature_matrix(features).T[_COLS]
        if rows.shape[1] == 0:
            raise ValueError("normalisers need at least one city")
        return cls._from_range(rows.min(axis=1), rows.max(axis=1))

    @classmethod
    def _from_range(cls, lo: np.ndarray, hi: np.ndarray) -> Normalisers:
        """From per-factor (FACTORS order) minima and maxima of the compared features."""
        span = hi - lo
        return cls(h_max=float(span[0]), a_max=float(span[3]), alt_max=float(span[2]), n_max=float(hi[4]))

    def denominators(self) -> np.ndarray:
        """Per-factor denominators in FACTORS order (1 for coverage), zeros replaced by a tiny epsilon."""
        return np.maximum([self.h_max, 1.0, self.alt_max, self.a_max, self.n_max], _EPS)


def factor_scores(new: CityFeatures | np.ndarray, library: Library, norms: Normalisers | None = None) -> np.ndarray:
    """[n, 5] factor scores (FACTORS order) of ``new`` against each library entry, in [0, 1].

    ``norms`` defaults to the normalisers of the library plus ``new``. Scoring against one model
    (e.g. S_env of M_G, docs/method.md §5) should pass the full library's normalisers: over two cities every
    differing factor scores 0.
    """
    lib, x = feature_matrix(library), _vector(new)
    rows, xs = lib.T[_COLS], x[_COLS]  # [5, n] copy: contiguous rows keep the elementwise work fast
    if norms is None:
        if rows.shape[1] == 0:
            return np.empty((0, len(FACTORS)))
        norms = Normalisers._from_range(np.minimum(rows.min(axis=1), xs), np.maximum(rows.max(axis=1), xs))
    rows -= xs[:, None]
    np.abs(rows, out=rows)
    rows *= (-1.0 / norms.denominators())[:, None]
    rows += 1.0
    return np.clip(rows, 0.0, 1.0, out=rows).T


def composite(factors: np.ndarray, weights: SimilarityWeights = SimilarityWeights()) -> np.ndarray:
    """S = sum_k w_k S_k / sum_k w_k for [..., 5] factor scores."""
    w = weights.as_array()
    return np.asarray(factors, dtype=np.float64) @ (w / w.sum())


def similarity(
    new: CityFeatures | np.ndarray,
    library: Library,
    weights: SimilarityWeights = SimilarityWeights(),
    norms: Normalisers | None = None,
) -> np.ndarray:
    """[n] composite similarity of ``new`` to each library entry, in [0, 1]."""
    return composite(factor_scores(new, library, norms), weights)


@dataclass
class Decision:
    """Outcome of model selection: ``index`` of the chosen library entry, or None with
    ``fallback`` True when the best ``score`` is below ``tau`` (use M_G). ``score`` is the best
    score (NaN for an empty library); ``scores`` [n] and ``factors`` [n, 5] are kept for logging."""

    index: int | None
    score: float
    scores: np.ndarray
    factors: np.ndarray
    fallback: bool
    tau: float


def select(
    new: CityFeatures | np.ndarray,
    library_features: Library,
    tau: float = 0.6,
    weights: SimilarityWeights = SimilarityWeights(),
    norms: Normalisers | None = None,
) -> Decision:
    """M* = argmax_i S if max_i S >= tau, else the fallback. Ties go to the lowest index."""
    if not 0.0 <= tau <= 1.0:
        raise ValueError(f"tau must lie in [0, 1], got {tau}")
    factors = factor_scores(new, library_features, norms)
    scores = composite(factors, weights)
    if len(scores) == 0:
        return Decision(None, float("nan"), scores, factors, True, tau)
    best = int(np.argmax(scores))  # first maximum: the lowest index wins a tie
    score = float(scores[best])
    return Decision(best if score >= tau else None, score, scores, factors, score < tau, tau)


@dataclass
class Choice:
    """Model selection over a library's rows: ``rows`` are the candidates (``decision.scores[i]`` is
    row ``rows[i]``'s score), ``decision`` the outcome over them."""

    rows: np.ndarray
    decision: Decision

    @property
    def best_row(self) -> int | None:
        """The library row of the best score (None without candidates); chosen unless it fell back."""
        if len(self.rows) == 0:
            return None
        return int(self.rows[int(np.argmax(self.decision.scores))])

    @property
    def chosen_row(self) -> int | None:
        return None if self.decision.fallback else self.best_row


def choose(
    new: CityFeatures | np.ndarray,
    library: Library,
    converged: np.ndarray,
    *,
    tau: float = 0.6,
    weights: SimilarityWeights = SimilarityWeights(),
    selectable: str = "converged",
    exclude_row: int | None = None,
    feature_range: tuple[np.ndarray, np.ndarray] | None = None,
) -> Choice:
    """The model-selection rule, one function for the ``selection`` strategy and the Near-RT RIC.

    ``library``: one row per library city (its best model's city features), ``converged``: whether
    each model met the criterion in its own city. Candidates are every row but ``exclude_row`` (the
    new city's own model is not a transfer), only converged ones unless ``selectable="all"``. The
    normalisers span every library city but ``exclude_row`` plus the new city, whichever are
    selectable. ``feature_range``: that span's per-column (min, max) without the new city, if the
    caller keeps it (the Near-RT RIC caches it per library snapshot).
    """
    if selectable not in ("converged", "all"):
        raise ValueError(f"selectable must be 'converged' or 'all', got {selectable!r}")
    m, x = feature_matrix(library), _vector(new)
    conv = np.asarray(converged, dtype=bool).reshape(-1)
    if len(conv) != len(m):
        raise ValueError(f"converged has {len(conv)} entries for {len(m)} library rows")
    keep = np.ones(len(m), bool)
    if exclude_row is not None:
        keep[exclude_row] = False
    rows = np.flatnonzero(keep if selectable == "all" else keep & conv)
    if feature_range is None and keep.any():
        feature_range = (m[keep].min(axis=0), m[keep].max(axis=0))
    lo, hi = (x, x) if feature_range is None else (np.minimum(feature_range[0], x), np.maximum(feature_range[1], x))
    norms = Normalisers._from_range(lo[_COLS], hi[_COLS])
    return Choice(rows, select(x, m[rows], tau=tau, weights=weights, norms=norms))


def _ranks(x: np.ndarray) -> np.ndarray:
    """Average ranks (ties share their mean rank) along axis 0 of an [m, k] array."""
    m, k = x.shape
    order = np.argsort(x, axis=0, kind="stable")
    xs = np.take_along_axis(x, order, axis=0)
    starts = np.vstack([np.ones((1, k), bool), xs[1:] != xs[:-1]])
    group = np.cumsum(starts, axis=0) - 1 + np.arange(k) * m  # ids unique across columns
    pos = np.broadcast_to(np.arange(m, dtype=np.float64)[:, None], (m, k))
    mean_pos = np.bincount(group.ravel(), pos.ravel()) / np.maximum(np.bincount(group.ravel()), 1)
    ranks = np.empty_like(xs)
    np.put_along_axis(ranks, order, mean_pos[group], axis=0)
    return ranks


def _spearman(scores: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Spearman correlation of each column of [m, k] ``scores`` with [m] ``target`` (0 if constant)."""
    rs = _ranks(scores)
    rs -= rs.mean(axis=0)
    rt = _ranks(target[:, None])[:, 0]
    rt -= rt.mean()
    denom = np.sqrt((rs**2).sum(axis=0) * (rt**2).sum())
    return np.divide(rs.T @ rt, denom, out=np.zeros(scores.shape[1]), where=denom > 0)


def fit_weights(
    samples: Sequence[tuple[np.ndarray, float]],
    n_candidates: int = 4000,
    refine_rounds: int = 4,
    seed: int = 0,
    drop_nan: bool = False,
) -> tuple[SimilarityWeights, float]:
    """Weights (>= 0, sum 1) whose composite best rank-predicts transfer speed-ups; returns them
    and the Spearman correlation reached between the composite and -ratio.

    A sample is (factor scores [5] of a (source, target) pair, ratio = T_adapt(transfer) /
    T_adapt(scratch) on that target). Spearman is piecewise constant, so this searches: equal
    weights, the simplex vertices, ``n_candidates`` seeded Dirichlet draws, then ``refine_rounds``
    rounds of draws ever closer around the best; earlier candidates win ties (equal weights first).
    Deterministic given ``seed``. A NaN ratio (never converged) ranks worst, tied with the other
    NaNs; ``drop_nan`` drops it instead (callers that know the budget may impute budget / T_scratch).
    """
    if len(samples) < 3:
        raise ValueError(f"fit_weights needs at least 3 samples, got {len(samples)}")
    factors = np.array([np.asarray(f, dtype=np.float64).reshape(-1) for f, _ in samples]).reshape(len(samples), -1)
    if factors.shape[1] != len(FACTORS):
        raise ValueError(f"each sample needs {len(FACTORS)} factor scores, got {factors.shape[1]}")
    ratios = np.array([r for _, r in samples], dtype=np.float64)
    if drop_nan:
        factors, ratios = factors[~np.isnan(ratios)], ratios[~np.isnan(ratios)]
    if len(ratios) < 3:
        raise ValueError(f"fit_weights needs at least 3 samples with a ratio, got {len(ratios)}")
    target = -np.where(np.isnan(ratios), np.inf, ratios)
    rng = np.random.default_rng(seed)
    k = len(FACTORS)
    candidates = np.vstack([np.full(k, 1.0 / k), np.eye(k), rng.dirichlet(np.ones(k), n_candidates)])
    corr = _spearman(factors @ candidates.T, target)
    best = int(np.argmax(corr))
    w_best, c_best = candidates[best], float(corr[best])
    for concentration in 50.0 * 4.0 ** np.arange(refine_rounds):
        local = rng.dirichlet(w_best * concentration + 0.05, max(n_candidates // 4, 1))
        corr = _spearman(factors @ local.T, target)
        i = int(np.argmax(corr))
        if corr[i] > c_best:
            w_best, c_best = local[i], float(corr[i])
    return SimilarityWeights(*map(float, np.clip(w_best / w_best.sum(), 0.0, 1.0))), c_best
