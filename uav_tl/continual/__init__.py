"""Continual learning of the fallback model M_G: similarity-weighted federated averaging (docs/method.md §5).

Names load on first use (:mod:`uav_tl.lazy`): the typed config (:mod:`uav_tl.continual.config`) is
read without torch."""

from uav_tl.lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "uav_tl.continual.config": ["CLConfig", "WEIGHTINGS", "quick_cl"],
        "uav_tl.continual.fedavg": [
            "AggregationError",
            "Client",
            "ContinualLearner",
            "aggregate",
            "aggregation_weights",
        ],
    },
)
