"""Continual learning of the fallback model M_G: similarity-weighted federated averaging (SPEC §5)."""

from uav_tl.continual.fedavg import (
    AggregationError, CLConfig, Client, ContinualLearner, aggregate, aggregation_weights,
)

__all__ = ["AggregationError", "CLConfig", "Client", "ContinualLearner", "aggregate", "aggregation_weights"]
