"""The paper's O-RAN placement (docs/method.md §6) as a small, real service.

* Near-RT RIC (:mod:`~uav_tl.oran.near_rt`): the model library's read side, the city-similarity
  and model-selection xApps, dispatch of the chosen model; every decision timed against a budget.
* Non-RT RIC (:mod:`~uav_tl.oran.non_rt`): the transfer-learning and continual-learning rApps
  (:mod:`~uav_tl.oran.rapps`), run as jobs persisted in SQLite (:mod:`~uav_tl.oran.jobs`).
* A1 (:mod:`~uav_tl.oran.a1`): policy types and instances after the O-RAN SC A1 mediator; the
  model-selection policy (tau, weights, fallback rule) is enforced by the selection xApp.
* :class:`ORAN` (in process) and :func:`create_app` (FastAPI, ``python -m uav_tl.oran serve``).

Names are imported lazily, so ``import uav_tl.oran`` stays cheap.
"""

from __future__ import annotations

__all__ = ["ORAN", "ORANConfig", "create_app"]


def __getattr__(name: str):
    if name == "ORAN":
        from uav_tl.oran.service import ORAN

        return ORAN
    if name == "ORANConfig":
        from uav_tl.oran.config import ORANConfig

        return ORANConfig
    if name == "create_app":
        from uav_tl.oran.app import create_app

        return create_app
    raise AttributeError(f"module 'uav_tl.oran' has no attribute {name!r}")
