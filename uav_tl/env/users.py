"""Launch and target areas, and the moving users that define the target.

User model (one independent copy per UAV slot of a batched world):

* a hotspot centre c_e lives in the target area; at each new episode e it drifts,
  c_e = reflect(c_{e-1} + N(0, drift^2 I)) (reflected at the area's edges), so the user
  distribution changes between episodes and, over time, covers the whole target area;
* M users are drawn around it, u_j ~ N(c_e, spread^2 I), clipped to the target area;
* the target q_t (where the UAV, a flying O-RU, should hover) is the users' centroid.

The first centre of each slot is uniform in the target area. Everything is vectorised over
slots with numpy and seeded through a ``numpy.random.Generator``.
"""

from __future__ import annotations

import numpy as np

from uav_tl.cities.geometry import Area
from uav_tl.env.config import UserModel


class MovingUsers:
    """Per-slot hotspot state; ``next_targets(slots)`` advances those slots by one episode."""

    def __init__(self, area: Area, model: UserModel, n_slots: int, rng: np.random.Generator):
        self.area, self.model, self.rng = area, model, rng
        self.centres = area.sample(rng, n_slots)

    def next_targets(self, slots: np.ndarray) -> np.ndarray:
        lo, hi, m = self.area.lo, self.area.hi, self.model
        c = self.centres[slots] + self.rng.normal(0.0, m.drift_m, size=(len(slots), 2))
        c = _reflect(c, lo, hi)
        self.centres[slots] = c
        users = c[:, None, :] + self.rng.normal(0.0, m.spread_m, size=(len(slots), m.n_users, 2))
        return np.clip(users, lo, hi).mean(axis=1)


def _reflect(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    span = hi - lo
    y = np.mod(x - lo, 2 * span)
    return lo + np.where(y > span, 2 * span - y, y)


class MultiCityUsers:
    """The users of several cities' target areas at once: one hotspot per (city, slot), so a slot
    that flies city c again finds the hotspot it left there. ``next_targets(slots, cities)`` advances
    the hotspot of each slot in its episode's city by one episode, vectorised over slots."""

    def __init__(self, areas: list[Area], model: UserModel, n_slots: int, rng: np.random.Generator):
        self.model, self.rng = model, rng
        self.lo = np.stack([a.lo for a in areas])  # [K, 2]
        self.hi = np.stack([a.hi for a in areas])
        self.centres = np.stack([a.sample(rng, n_slots) for a in areas])  # [K, N, 2]

    def next_targets(self, slots: np.ndarray, cities: np.ndarray) -> np.ndarray:
        lo, hi, m = self.lo[cities], self.hi[cities], self.model
        c = self.centres[cities, slots] + self.rng.normal(0.0, m.drift_m, size=(len(slots), 2))
        c = _reflect(c, lo, hi)
        self.centres[cities, slots] = c
        users = c[:, None, :] + self.rng.normal(0.0, m.spread_m, size=(len(slots), m.n_users, 2))
        return np.clip(users, lo[:, None], hi[:, None]).mean(axis=1)
