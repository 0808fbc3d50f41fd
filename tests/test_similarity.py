"""City similarity and model selection (docs/method.md §4.2-4.3, §7.1): hand-computed factors, tau, fallback,
fitted weights."""

import numpy as np
import pytest

from uav_tl.cities.features import CityFeatures
from uav_tl.cities.procedural import PAPER_CITIES
from uav_tl.transfer import (
    FACTORS,
    Normalisers,
    SimilarityWeights,
    composite,
    factor_scores,
    feature_matrix,
    fit_weights,
    select,
    similarity,
)

NAMES = list(PAPER_CITIES)
ALL = [PAPER_CITIES[n] for n in NAMES]

# Normalisers over the seven paper cities (docs/method.md §7.1), by hand:
H_MAX = 31.20 - 9.82  # mean height: Rosslyn - York = 21.38 m
ALT_MAX = 200 - 40  # UAV altitude: London - Beijing = 160 m
A_MAX = 1290853.62 - 305200.00  # area: London - Rosslyn = 985653.62 m^2
N_MAX = 10  # most stations: London


def _score(new: str, other: str) -> tuple[np.ndarray, float]:
    return factor_scores(PAPER_CITIES[new], ALL)[NAMES.index(other)], float(
        similarity(PAPER_CITIES[new], ALL)[NAMES.index(other)]
    )


def test_normalisers_of_the_paper_cities():
    n = Normalisers.from_features(ALL)
    assert (n.h_max, n.alt_max, n.a_max, n.n_max) == pytest.approx((H_MAX, ALT_MAX, A_MAX, N_MAX))


def test_york_vs_birmingham_by_hand():
    expected = [
        1 - abs(9.82 - 22.61) / H_MAX,  # height: 1 - 12.79 / 21.38 = 0.401777
        1 - abs(0.4918 - 0.5925),  # coverage: 1 - 0.1007 = 0.8993
        1 - abs(50 - 100) / ALT_MAX,  # altitude: 1 - 50 / 160 = 0.6875
        1 - abs(629907.38 - 769034.69) / A_MAX,  # map size: 1 - 139127.31 / 985653.62 = 0.858848
        1 - abs(8 - 4) / N_MAX,  # stations: 1 - 4 / 10 = 0.6
    ]
    assert expected == pytest.approx([0.401777, 0.8993, 0.6875, 0.858848, 0.6], abs=1e-6)
    factors, s = _score("york", "birmingham")
    assert factors == pytest.approx(expected, abs=1e-12)
    assert s == pytest.approx((0.401777 + 0.8993 + 0.6875 + 0.858848 + 0.6) / 5, abs=1e-6)  # 0.689485


def test_ottawa_vs_rosslyn_by_hand():
    expected = [
        1 - abs(15.30 - 31.20) / H_MAX,  # 1 - 15.90 / 21.38 = 0.256314
        1 - abs(0.7170 - 0.6870),  # 1 - 0.03 = 0.97
        1 - abs(70 - 140) / ALT_MAX,  # 1 - 70 / 160 = 0.5625
        1 - abs(604800.00 - 305200.00) / A_MAX,  # 1 - 299600 / 985653.62 = 0.696039
        1 - abs(4 - 3) / N_MAX,  # 0.9
    ]
    assert expected == pytest.approx([0.256314, 0.97, 0.5625, 0.696039, 0.9], abs=1e-6)
    factors, s = _score("ottawa", "rosslyn")
    assert factors == pytest.approx(expected, abs=1e-12)
    assert s == pytest.approx((0.256314 + 0.97 + 0.5625 + 0.696039 + 0.9) / 5, abs=1e-6)  # 0.676971


def test_beijing_vs_york_by_hand():
    expected = [
        1 - abs(10.38 - 9.82) / H_MAX,  # 1 - 0.56 / 21.38 = 0.973807
        1 - abs(0.4715 - 0.4918),  # 1 - 0.0203 = 0.9797
        1 - abs(40 - 50) / ALT_MAX,  # 1 - 10 / 160 = 0.9375
        1 - abs(558407.31 - 629907.38) / A_MAX,  # 1 - 71500.07 / 985653.62 = 0.927459
        1 - abs(3 - 8) / N_MAX,  # 0.5
    ]
    assert expected == pytest.approx([0.973807, 0.9797, 0.9375, 0.927459, 0.5], abs=1e-6)
    factors, s = _score("beijing", "york")
    assert factors == pytest.approx(expected, abs=1e-12)
    assert s == pytest.approx((0.973807 + 0.9797 + 0.9375 + 0.927459 + 0.5) / 5, abs=1e-6)  # 0.863693


def test_matrix_of_the_paper_cities_is_symmetric_with_unit_diagonal():
    m = np.array([similarity(c, ALL) for c in ALL])
    assert m.shape == (7, 7)
    np.testing.assert_allclose(m, m.T, atol=1e-12)
    np.testing.assert_allclose(np.diag(m), 1.0)
    assert ((m >= 0) & (m <= 1)).all()
    assert factor_scores(ALL[0], ALL).shape == (7, len(FACTORS))


def test_vectorised_equals_a_loop_over_entries():
    rng = np.random.default_rng(3)
    lib = [
        CityFeatures(*rng.uniform([1e5, 0.1, 5, 20, 1, 30], [2e6, 0.9, 40, 300, 12, 200]).tolist()) for _ in range(50)
    ]
    new = lib[7]
    norms = Normalisers.from_features(lib)
    w = SimilarityWeights(0.5, 0.1, 0.2, 0.0, 0.7)
    vec = similarity(new, feature_matrix(lib), w, norms)
    loop = [similarity(new, [c], w, norms)[0] for c in lib]
    np.testing.assert_allclose(vec, loop, atol=1e-12)
    np.testing.assert_allclose(factor_scores(new, lib), factor_scores(new, feature_matrix(lib)))


def test_tau_and_fallback():
    lib = [PAPER_CITIES[n] for n in ("birmingham", "manchester", "london", "rosslyn")]
    york = PAPER_CITIES["york"]
    high = select(york, lib, tau=0.99)
    assert high.fallback and high.index is None and high.score < 0.99 and len(high.scores) == 4
    low = select(york, lib, tau=0.0)
    assert not low.fallback and low.index == int(np.argmax(low.scores)) and low.score == low.scores.max()
    assert select(york, lib, tau=low.score).index == low.index  # max >= tau selects
    for tau in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError):
            select(york, lib, tau=tau)


def test_ties_go_to_the_lowest_index():
    york = PAPER_CITIES["york"]
    d = select(york, [PAPER_CITIES["london"], york, york], tau=0.0)
    assert d.index == 1 and d.score == pytest.approx(1.0)


def test_empty_library_falls_back():
    d = select(PAPER_CITIES["york"], [])
    assert d.fallback and d.index is None and np.isnan(d.score)
    assert d.scores.shape == (0,) and d.factors.shape == (0, 5)


def test_identical_cities_score_one():
    york = PAPER_CITIES["york"]
    assert similarity(york, [york, york]) == pytest.approx([1.0, 1.0])
    n = Normalisers.from_features([york])
    assert n.h_max == 0 and n.a_max == 0
    other = PAPER_CITIES["beijing"]
    assert factor_scores(other, [york], n)[0, 0] == 0.0  # zero normaliser, nonzero difference


def test_weights_validation():
    assert SimilarityWeights().as_array() == pytest.approx([0.2] * 5)
    assert SimilarityWeights(1, 1, 0, 0, 0.5).normalised().as_array() == pytest.approx([0.4, 0.4, 0, 0, 0.2])
    for bad in ((0, 0, 0, 0, 0), (1.2, 0, 0, 0, 0), (-0.1, 0.5, 0.5, 0.5, 0.5), (float("nan"),) + (0.2,) * 4):
        with pytest.raises(ValueError):
            SimilarityWeights(*bad)
    f = factor_scores(PAPER_CITIES["york"], ALL)
    only_height = SimilarityWeights(1, 0, 0, 0, 0)
    np.testing.assert_allclose(composite(f, only_height), f[:, 0])
    np.testing.assert_allclose(composite(f, SimilarityWeights(0.5, 0.5, 0.5, 0.5, 0.5)), f.mean(axis=1))


def test_fit_weights_recovers_planted_weights():
    rng = np.random.default_rng(1)
    planted = np.array([0.4, 0.25, 0.15, 0.15, 0.05])
    factors = rng.uniform(size=(100, 5))
    ratios = np.exp(-3 * factors @ planted) + 0.2  # lower ratio for higher planted composite
    samples = list(zip(factors, ratios))
    w, corr = fit_weights(samples, seed=0)
    assert corr > 0.999
    assert np.abs(w.as_array() - planted).sum() < 0.05
    assert w.as_array().sum() == pytest.approx(1.0)
    assert fit_weights(samples, seed=0) == (w, corr)


def test_fit_weights_nan_ratios_and_too_few_samples():
    rng = np.random.default_rng(2)
    planted = np.array([0.0, 0.0, 0.0, 0.3, 0.7])
    factors = rng.uniform(size=(40, 5))
    ratios = 2.0 - factors @ planted
    ratios[np.argsort(factors @ planted)[:4]] = np.nan  # the four worst matches never converged
    _, corr = fit_weights(list(zip(factors, ratios)))
    assert corr > 0.99
    _, corr_drop = fit_weights(list(zip(factors, ratios)), drop_nan=True)
    assert corr_drop > 0.99
    with pytest.raises(ValueError):
        fit_weights(list(zip(factors[:2], ratios[:2])))
    with pytest.raises(ValueError):
        fit_weights([(factors[i], np.nan) for i in range(5)] + [(factors[5], 1.0)], drop_nan=True)
