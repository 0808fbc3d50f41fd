"""The model library's records and the interface every store implements (SPEC §4-6).

A library holds one :class:`ModelEntry` per trained Q-network (its ``state_dict`` kept beside it)
and a table of :class:`HistoryRecord` rows, one per transfer run.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field, replace
from typing import Optional

import torch

from uav_tl.cities.features import FEATURE_NAMES

KINDS = ("city", "fallback")  # "fallback" is M_G, trained in the synthetic average city


class LibraryError(ValueError):
    """The library cannot do what was asked: unknown entry, damaged file, foreign or corrupt index."""


@dataclass(kw_only=True)
class ModelEntry:
    """One trained model. ``id``, ``version``, ``created_at`` and ``weights_sha256`` are set by the store."""

    id: str = ""  # uuid4 hex
    city: str
    kind: str  # "city" or "fallback"
    version: int = 0  # 1, 2, ... per (city, kind)
    features: dict  # CityFeatures.as_dict() of the city it was trained in
    config: dict = field(default_factory=dict)  # the training config
    seed: int = 0
    strategy: str = "scratch"  # how it was trained: scratch, a transfer strategy, federated, ...
    parent_id: Optional[str] = None  # lineage: the entry it started from
    t_adapt_episodes: Optional[int] = None  # episodes to converge; None: did not converge
    final_success: Optional[float] = None
    final_regret: Optional[float] = None
    curve: list = field(default_factory=list)  # evaluation points, e.g. [{"episode": 100, "success": 0.4}]
    network: dict = field(default_factory=dict)  # e.g. {"obs_dim": 8, "hidden": [128, 128], "n_actions": 4}
    created_at: float = 0.0  # unix time
    weights_sha256: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def converged(self) -> bool:
        return self.t_adapt_episodes is not None


@dataclass(kw_only=True)
class HistoryRecord:
    """One transfer run: which source was tried on which target city, and how it went."""

    source_id: Optional[str] = None  # None: trained from scratch
    source_city: Optional[str] = None
    target_city: str
    strategy: str
    seed: int = 0
    t_adapt_episodes: Optional[int] = None
    zero_shot_success: Optional[float] = None
    final_success: Optional[float] = None
    final_regret: Optional[float] = None
    similarity: Optional[float] = None
    scratch_baseline_episodes: Optional[float] = None
    run_dir: str = ""
    created_at: Optional[float] = None  # set by the store when None
    extra: dict = field(default_factory=dict)


def non_finite_tensors(state_dict: dict[str, torch.Tensor]) -> list[str]:
    """Names of the floating-point tensors that hold a NaN or an infinity (a model with any is
    never stored or served)."""
    return [k for k, v in state_dict.items() if v.is_floating_point() and not bool(torch.isfinite(v).all())]


def checked_entry(entry: ModelEntry) -> ModelEntry:
    """``entry`` with its kind, city and features checked (a CityFeatures is turned into its dict)."""
    if entry.kind not in KINDS:
        raise LibraryError(f"model kind must be one of {', '.join(KINDS)}, not {entry.kind!r}")
    if not isinstance(entry.city, str) or not entry.city:
        raise LibraryError(f"model city must be a non-empty name, not {entry.city!r}")
    features = entry.features.as_dict() if hasattr(entry.features, "as_dict") else entry.features
    missing = [k for k in FEATURE_NAMES if not isinstance(features, dict) or k not in features]
    if missing:
        raise LibraryError(f"features of the {entry.city} model lack {', '.join(missing)} "
                           "(pass CityFeatures.as_dict())")
    return replace(entry, features=dict(features))


def best_of(entries: list[ModelEntry]) -> Optional[ModelEntry]:
    """The converged entry that adapted fastest (ties: higher final success, then older); where
    none converged, the one with the highest final success; None for no entries."""
    if not entries:
        return None

    def success(e: ModelEntry) -> float:
        return e.final_success if e.final_success is not None else float("-inf")

    converged = [e for e in entries if e.converged]
    if converged:
        return min(converged, key=lambda e: (e.t_adapt_episodes, -success(e), e.created_at))
    return max(entries, key=lambda e: (success(e), -e.created_at))


class ModelStore(abc.ABC):
    """A persistent set of models plus a transfer history. Queries return entries ordered by creation."""

    @abc.abstractmethod
    def add(self, entry: ModelEntry, state_dict: dict[str, torch.Tensor]) -> ModelEntry:
        """Store ``state_dict`` and ``entry`` (its id, version, created_at and sha256 are assigned here)."""

    @abc.abstractmethod
    def get(self, id: str) -> ModelEntry:
        """The entry with this id; LibraryError if there is none."""

    @abc.abstractmethod
    def load_weights(self, id: str) -> dict[str, torch.Tensor]:
        """The entry's ``state_dict`` on the CPU, checked against its sha256."""

    def weights_bytes(self, id: str) -> bytes:
        """The entry's weights as a safetensors file (what dispatch sends); stores that keep the
        file override this to return it as stored."""
        import safetensors.torch

        return safetensors.torch.save(self.load_weights(id))

    @abc.abstractmethod
    def list(self, kind: Optional[str] = None, city: Optional[str] = None) -> list[ModelEntry]:
        """Entries, oldest first, optionally of one kind and/or city."""

    @abc.abstractmethod
    def add_history(self, record: HistoryRecord) -> None:
        """Append a transfer-history record."""

    @abc.abstractmethod
    def history(self, target_city: Optional[str] = None) -> list[HistoryRecord]:
        """History records, oldest first, optionally for one target city."""

    @abc.abstractmethod
    def __len__(self) -> int:
        """Number of model entries."""

    def latest(self, kind: str, city: Optional[str] = None) -> Optional[ModelEntry]:
        """The newest entry of ``kind`` (and ``city``), or None."""
        entries = self.list(kind=kind, city=city)
        return entries[-1] if entries else None

    def versions(self, city: str, kind: str) -> list[ModelEntry]:
        """All versions of (city, kind), version 1 first."""
        return sorted(self.list(kind=kind, city=city), key=lambda e: e.version)

    def best_for_city(self, city: str) -> Optional[ModelEntry]:
        """The city's model to transfer from: see :func:`best_of`."""
        return best_of(self.list(kind="city", city=city))

    def similarity_entries(self) -> list[ModelEntry]:
        """The best entry of every city (kind "city"), for model selection; cities ordered by first entry."""
        by_city: dict[str, list[ModelEntry]] = {}
        for entry in self.list(kind="city"):
            by_city.setdefault(entry.city, []).append(entry)
        best = (best_of(entries) for entries in by_city.values())
        return [e for e in best if e is not None]

    def fallback(self) -> Optional[ModelEntry]:
        """The newest M_G (kind "fallback"), or None."""
        return self.latest("fallback")
