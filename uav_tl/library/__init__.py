"""The model library (docs/method.md §4-6): trained Q-networks with their city features, M_G's versions and
the transfer history, kept on disk for transfer runs, model selection, continual learning and O-RAN."""

from uav_tl.library.sqlite import SQLiteLibrary, open_library
from uav_tl.library.store import (
    BUILD_HINT,
    GENERALIST_CITY,
    KINDS,
    HistoryRecord,
    LibraryError,
    LibraryMissing,
    ModelEntry,
    ModelStore,
    check_weights,
    non_finite_tensors,
    of_network,
    same_network,
)

__all__ = [
    "BUILD_HINT",
    "GENERALIST_CITY",
    "KINDS",
    "HistoryRecord",
    "LibraryError",
    "LibraryMissing",
    "ModelEntry",
    "ModelStore",
    "SQLiteLibrary",
    "check_weights",
    "of_network",
    "same_network",
    "non_finite_tensors",
    "open_library",
]
