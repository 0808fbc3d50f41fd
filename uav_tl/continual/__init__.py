"""Continual learning of the fallback model M_G: similarity-weighted federated averaging (docs/method.md §5)."""

from uav_tl.continual.fedavg import (
    AggregationError,
    CLConfig,
    Client,
    ContinualLearner,
    aggregate,
    aggregation_weights,
)

__all__ = ["AggregationError", "CLConfig", "Client", "ContinualLearner", "aggregate", "aggregation_weights"]
