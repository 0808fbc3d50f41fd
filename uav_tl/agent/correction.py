"""A model of where the operator's prior errs: the residual truth - prior of psi, cell by cell, from
what an operator knows of any city without measuring it (``network=twin_correction``).

The mapping learner (:mod:`uav_tl.agent.mapping`) learns one city's true map from its flights. What
carries to another city is not that map but how the prior was wrong there: a twin under-predicts
outage behind tall buildings, over-predicts it in a station's main lobe, misses what a re-tilt
changed. :class:`TwinCorrection` is that knowledge as a small model over per-cell features
(:func:`cell_features`): the prior's psi and SINR, the prior smoothed at 25 and 50 m, the building
height at the cell and around it, the share of built cells around it, the distances to the two
nearest sites and the elevation angle to the nearest. It is linear in the features and their
squares (:func:`design`), with fixed scales (no statistics of the city it was fitted in), so two
cities' models average into one whose prediction is the average of theirs: continual learning's
FedAvg and the model library handle it as they handle a Q-network (a signature, a state_dict of one
float tensor).

It is fitted by ridge regression on the cells a city's flights measured (:func:`fit_correction`),
shrunk toward the model it started from (a transferred one, or none), so a learner that started from
another city's correction refines it rather than forgets it. ``docs/twin.md`` measures what it
carries.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
from scipy.ndimage import gaussian_filter
from torch import nn

from uav_tl.agent.network import SignatureError

# what each column of cell_features() is (the signature's n_features counts them)
FEATURES = (
    "prior_psi",
    "prior_sinr",  # dB, clipped to [-20, 40], mapped to [0, 1]
    "prior_psi_25m",  # the prior's psi smoothed by a Gaussian of 25 m
    "prior_psi_50m",
    "height",  # building height at the cell over the UAV's altitude, at most 1
    "height_25m",
    "built_share_25m",  # the share of cells with a building, Gaussian-weighted over 25 m
    "site_nearness_1",  # 1 / (1 + d / 250 m), d the distance to the nearest site
    "site_nearness_2",  # ... to the second nearest
    "site_elevation",  # the angle from the nearest site's mean height up to the UAV, over 90 degrees
)
# Every feature lies in [0, 1] whatever the city (no distance or height grows without bound), so a
# model fitted in one city does not extrapolate its squares far in another.
SIGNATURE_KIND = "twin_correction"


def smooth(field: np.ndarray, length_m: float, cell_m: float) -> np.ndarray:
    """A Gaussian blur of ``field`` by ``length_m`` (truncated at 3 sigma), renormalised at the edges
    so a constant field stays constant."""
    sigma = float(length_m) / float(cell_m)
    if sigma <= 0:
        return np.asarray(field, np.float64)
    blur = gaussian_filter(np.asarray(field, np.float64), sigma, mode="constant", truncate=3.0)
    norm = gaussian_filter(np.ones(np.shape(field)), sigma, mode="constant", truncate=3.0)
    return blur / norm


def cell_features(prior, heights: np.ndarray | None = None) -> np.ndarray:
    """``[cells, len(FEATURES)]`` float64: the features of every cell of ``prior`` (a
    :class:`~uav_tl.radio.RadioMap`, the map the UAV is shown), row-major like ``psi.reshape(-1)``.
    ``heights``: the building heights on the prior's grid (None: a map without geometry, all 0)."""
    psi = np.asarray(prior.psi, np.float64)
    if heights is None:
        heights = np.zeros_like(psi)
    heights = np.asarray(heights, np.float64)
    if heights.shape != psi.shape:
        raise ValueError(f"the building heights' grid {heights.shape} is not the radio map's {psi.shape}")
    cell, alt = float(prior.cell_size), max(float(prior.altitude), 1.0)
    ny, nx = psi.shape
    ys, xs = np.mgrid[0:ny, 0:nx]
    px, py = prior.origin[0] + (xs + 0.5) * cell, prior.origin[1] + (ys + 0.5) * cell
    st = np.asarray(prior.stations, np.float64).reshape(-1, 3)
    d = np.sort(np.hypot(px[..., None] - st[:, 0], py[..., None] - st[:, 1]), axis=-1)
    d1, d2 = d[..., 0], d[..., 1] if d.shape[-1] > 1 else d[..., 0]
    h = np.clip(heights / alt, 0.0, 1.0)
    columns = [
        psi,
        (np.clip(np.asarray(prior.sinr_db, np.float64), -20.0, 40.0) + 20.0) / 60.0,
        smooth(psi, 25.0, cell),
        smooth(psi, 50.0, cell),
        h,
        smooth(h, 25.0, cell),
        smooth((heights > 0).astype(np.float64), 25.0, cell),
        1.0 / (1.0 + d1 / 250.0),
        1.0 / (1.0 + d2 / 250.0),
        np.clip(np.arctan2(alt - st[:, 2].mean(), np.maximum(d1, 1.0)), 0.0, np.pi / 2) / (np.pi / 2),
    ]
    return np.stack([c.reshape(-1) for c in columns], -1)


def design(features: np.ndarray) -> np.ndarray:
    """The regression's terms: 1, the features, their squares (``[cells, 1 + 2 F]``)."""
    x = np.asarray(features, np.float64)
    return np.concatenate([np.ones((len(x), 1)), x, x**2], -1)


def fit_correction(features: np.ndarray, residual: np.ndarray, start: np.ndarray, ridge: float) -> np.ndarray:
    """The weights w minimising ``mean((design(x) w - residual)^2) + ridge * |w - start|^2``: least
    squares on the measured cells, shrunk toward the model the learner started from (zeros: no
    correction). With no cells it is ``start``."""
    start = np.asarray(start, np.float64)
    if len(features) == 0:
        return start.copy()
    z = design(features)
    n = len(z)
    lhs = z.T @ z / n + ridge * np.eye(z.shape[1])
    return np.linalg.solve(lhs, z.T @ np.asarray(residual, np.float64) / n + ridge * start)


class TwinCorrection(nn.Module):
    """The correction model (module docstring): ``forward(features) -> residual`` of psi per cell.
    Its signature is ``{"kind": "twin_correction", "n_features": F}``; its state_dict one tensor,
    ``weight`` (``[1 + 2 F]``), all zeros for no correction."""

    kind = SIGNATURE_KIND

    def __init__(self, n_features: int = len(FEATURES)):
        super().__init__()
        self.n_features = int(n_features)
        self.weight = nn.Parameter(torch.zeros(1 + 2 * self.n_features), requires_grad=False)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        x = features.to(self.weight.dtype)
        f = self.n_features
        w = self.weight
        return w[0] + x @ w[1 : 1 + f] + (x * x) @ w[1 + f :]

    def predict(self, features: np.ndarray) -> np.ndarray:
        """The residual of every row of ``features`` (numpy in and out, float64)."""
        return design(features) @ self.weight.detach().double().numpy()

    def signature(self) -> dict:
        return {"kind": self.kind, "n_features": self.n_features}

    @classmethod
    def signature_for(cls, agent_cfg=None, obs_dim: int = 0, patch_size: int = 0, n_actions: int = 0, env=None):
        return {"kind": SIGNATURE_KIND, "n_features": len(FEATURES)}

    @classmethod
    def from_signature(cls, sig: dict) -> "TwinCorrection":
        n = sig.get("n_features")
        if set(sig) - {"kind"} != {"n_features"} or not isinstance(n, int) or isinstance(n, bool) or n != len(FEATURES):
            raise SignatureError(
                f"the twin_correction signature {sig} must be exactly {{'kind': 'twin_correction', "
                f"'n_features': {len(FEATURES)}}}"
            )
        return cls(n)


def fit_on_maps(maps, ridge: float, cells_per_city: int = 20_000, seed: int = 0) -> np.ndarray:
    """One correction fitted on whole maps: ``maps`` yields (prior, heights or None, truth) per city,
    and ``cells_per_city`` cells of each (drawn with ``seed``) enter the fit. With every task city's
    map, the city flown included, it is the strongest "always the same model" a library could hold
    (the no-learning baseline ``uav_tl.training.evaluation.same_model_report`` flies it)."""
    xs, ys = [], []
    for prior, heights, truth in maps:
        x = cell_features(prior, heights)
        y = (np.asarray(truth.psi, np.float64) - np.asarray(prior.psi, np.float64)).reshape(-1)
        keep = np.random.default_rng(seed).choice(len(x), min(cells_per_city, len(x)), replace=False)
        xs.append(x[keep])
        ys.append(y[keep])
    x = np.concatenate(xs)
    return fit_correction(x, np.concatenate(ys), np.zeros(1 + 2 * x.shape[1]), ridge)


def corrected_prior(prior, heights, weight: np.ndarray):
    """``prior`` (a RadioMap) with the correction ``weight`` added to its psi (clipped to [0, 1])."""
    fix = design(cell_features(prior, heights)) @ np.asarray(weight, np.float64)
    psi = np.clip(np.asarray(prior.psi, np.float64) + fix.reshape(prior.psi.shape), 0.0, 1.0)
    return dataclasses.replace(prior, psi=psi)
