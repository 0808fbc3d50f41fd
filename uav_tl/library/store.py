"""The model library's records and the interface every store implements (docs/method.md §4-6).

A library holds one :class:`ModelEntry` per trained Q-network (its ``state_dict`` kept beside it)
and a table of :class:`HistoryRecord` rows, one per transfer run.
"""

from __future__ import annotations

import abc
import math
import numbers
from dataclasses import dataclass, field, replace
from typing import Optional

import safetensors.torch
import torch

from uav_tl.agent.network import SignatureError, canonical_signature, network_layout
from uav_tl.cities.features import FEATURE_NAMES
from uav_tl.names import name_error

# "fallback" is M_G, trained in the synthetic average city; "generalist" a map-aware model trained
# over several cities at once (its cities in ``extra["train_cities"]``, city ``GENERALIST_CITY``)
KINDS = ("city", "fallback", "generalist")
GENERALIST_CITY = "generalist"


BUILD_HINT = "python -m uav_tl.build_library"  # how a user fills a library (named in LibraryMissing's messages)


class LibraryMissing(RuntimeError):
    """The library lacks the models (or M_G) a strategy or a decision needs."""


class LibraryError(ValueError):
    """The library cannot do what was asked: unknown entry, damaged file, foreign or corrupt index."""


class ReadOnlyLibrary(LibraryError):
    """A write to a library opened read-only."""


class DamagedWeights(LibraryError):
    """A model's weight file does not match its recorded sha256, or cannot be read."""


class MissingWeights(LibraryError):
    """A model's weight file is not there."""


@dataclass(kw_only=True)
class ModelEntry:
    """One trained model. ``id``, ``version``, ``created_at`` and ``weights_sha256`` are set by the store."""

    id: str = ""  # uuid4 hex
    city: str
    kind: str  # "city", "fallback" or "generalist"
    version: int = 0  # 1, 2, ... per (city, kind)
    features: dict  # CityFeatures.as_dict() of the city it was trained in (a generalist: their mean)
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


# the dtype every Q-network computes in: weights are loaded into it (load_state_dict casts), so they
# are checked as it
NETWORK_DTYPE = torch.float32
# the floating-point dtypes a weight may be stored or uploaded in: the standard ones, which cast to
# float32 as numbers (float8 and the other narrow formats have no NaN/inf checks in torch, so no)
WEIGHT_DTYPES = (torch.float16, torch.bfloat16, torch.float32, torch.float64)


def non_finite_tensors(state_dict: dict[str, torch.Tensor]) -> list[str]:
    """Names of the tensors that hold a NaN or an infinity as the network's dtype, float32 (1e300
    in float64 is inf there): a model with any is never stored or served. Tensors of a dtype
    outside :data:`WEIGHT_DTYPES` are :func:`weight_dtype_problems`' business."""
    return [
        k
        for k, v in sorted(state_dict.items())
        if v.dtype in WEIGHT_DTYPES and not bool(torch.isfinite(v.to(NETWORK_DTYPE)).all())
    ]


def weight_dtype_problems(state_dict: dict[str, torch.Tensor]) -> list[str]:
    """``"name (dtype)"`` of each tensor whose dtype is not one of :data:`WEIGHT_DTYPES`, by name."""
    return [
        f"{k} ({str(v.dtype).removeprefix('torch.')})"
        for k, v in sorted(state_dict.items())
        if v.dtype not in WEIGHT_DTYPES
    ]


def check_weight_values(state_dict: dict[str, torch.Tensor]) -> None:
    """LibraryError (one line) unless every tensor of ``state_dict`` is of a standard floating-point
    dtype (:data:`WEIGHT_DTYPES`) and finite once cast to the network's float32. The one check of
    weights' values, at every door a model comes through: an O-RAN upload and a run's registration
    (:meth:`ModelStore.add`, through :func:`check_weights`) and a load from the library
    (:meth:`uav_tl.library.SQLiteLibrary.load_weights`, whatever the file's sha256 says)."""
    wrong = weight_dtype_problems(state_dict)
    if wrong:
        allowed = ", ".join(str(d).removeprefix("torch.") for d in WEIGHT_DTYPES)
        raise LibraryError(
            f"the model's weights must be floating-point tensors ({allowed}), "
            f"not {', '.join(wrong[:3])}{' ...' if len(wrong) > 3 else ''}"
        )
    nonfinite = non_finite_tensors(state_dict)
    if nonfinite:
        raise LibraryError(
            f"the model's weights hold NaN or inf values ({', '.join(nonfinite[:3])}"
            f"{' ...' if len(nonfinite) > 3 else ''}) as the network's float32; a diverged model is never stored"
        )


def network_shapes(network: dict) -> dict[str, tuple[int, ...]]:
    """The state_dict layout (name -> shape) of the Q-network that ``network`` (its signature,
    :mod:`uav_tl.agent.network`) declares. LibraryError if ``network`` describes no network."""
    if not isinstance(network, dict) or not network:
        raise LibraryError(
            "the model has no network signature: pass network={'obs_dim': ..., 'hidden': [...], "
            "'n_actions': ...} (the agent's network_signature())"
        )
    try:
        return network_layout(network)[1]
    except SignatureError as err:
        raise LibraryError(str(err)) from None
    except (TypeError, ValueError, RuntimeError, OverflowError) as err:  # a plugin network's own constructor
        raise LibraryError(
            f"the network signature {network} describes no network: {type(err).__name__}: {err}"
        ) from None


def of_network(entries, network: Optional[dict]) -> list["ModelEntry"]:
    """The entries that hold weights for ``network`` (None: all of them). Stored entries carry the
    canonical signature (:func:`checked_entry` writes it so), so only ``network`` is canonicalised,
    once; a ``network`` that describes no network matches nothing."""
    if network is None:
        return list(entries)
    try:
        want = canonical_signature(network)
    except SignatureError:
        return []
    return [e for e in entries if e.network == want]


def same_network(entry: "ModelEntry", network: Optional[dict]) -> bool:
    """Whether ``entry`` holds weights for ``network`` (None: any network)."""
    return bool(of_network([entry], network))


def check_weights(network: dict, state_dict: dict[str, torch.Tensor]) -> None:
    """LibraryError (one line) unless ``state_dict`` maps names to tensors that are exactly the
    declared network's, shape for shape, with values a network can hold (:func:`check_weight_values`)."""
    if not isinstance(state_dict, dict):
        raise LibraryError(f"state_dict must be a dict of tensors, not {type(state_dict).__name__}")
    bad = [k for k, v in state_dict.items() if not isinstance(k, str) or not isinstance(v, torch.Tensor)]
    if bad:
        raise LibraryError(f"state_dict must map names to tensors; bad items: {', '.join(map(repr, bad[:5]))}")
    check_weight_values(state_dict)
    expected = network_shapes(network)
    got = {k: tuple(v.shape) for k, v in state_dict.items()}
    problems = [
        f"{k} is missing (expected shape {shape})" if k not in got else f"{k} has shape {got[k]}, expected {shape}"
        for k, shape in expected.items()
        if got.get(k) != shape
    ]
    problems += [f"{k} (shape {shape}) is not in the network" for k, shape in got.items() if k not in expected]
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise LibraryError(f"the weights do not fit the network {dict(network)}: {problems[0]}{more}")


def _plain(value):
    """numpy / torch scalars as Python numbers."""
    if hasattr(value, "item") and not isinstance(value, (int, float)):
        try:
            return value.item()
        except (ValueError, RuntimeError):  # not a scalar: left for the checks to refuse
            return value
    return value


def _is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_finite(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def _metric_problem(entry: ModelEntry) -> Optional[str]:
    """What is wrong with the entry's claimed numbers (its seed, metrics and features), or None."""
    if not _is_int(entry.seed):
        return f"seed must be an integer, not {entry.seed!r}"
    if entry.t_adapt_episodes is not None and not (_is_int(entry.t_adapt_episodes) and entry.t_adapt_episodes >= 0):
        return f"t_adapt_episodes must be None or an integer >= 0, not {entry.t_adapt_episodes!r}"
    if entry.final_success is not None and not (_is_finite(entry.final_success) and 0 <= entry.final_success <= 1):
        return f"final_success must be None or a number in [0, 1], not {entry.final_success!r}"
    if entry.final_regret is not None and not (_is_finite(entry.final_regret) and entry.final_regret >= 0):
        return f"final_regret must be None or a finite number >= 0, not {entry.final_regret!r}"
    bad = next((k for k, v in entry.features.items() if not _is_finite(v)), None)
    if bad is not None:
        return f"feature {bad} must be a finite number, not {entry.features[bad]!r}"
    return None


def checked_entry(entry: ModelEntry) -> ModelEntry:
    """``entry`` with its kind, city, features, seed, claimed metrics and network signature checked
    (a CityFeatures is turned into its dict, numpy / torch scalars into Python numbers); its id,
    version, created_at and weights_sha256 are the store's to set."""
    if entry.kind not in KINDS:
        raise LibraryError(f"model kind must be one of {', '.join(KINDS)}, not {entry.kind!r}")
    if why := name_error("model city", entry.city):  # a city's name names its folders and files elsewhere
        raise LibraryError(why)
    if entry.kind == "generalist":
        cities = (entry.extra or {}).get("train_cities")
        if entry.city != GENERALIST_CITY:
            raise LibraryError(f"a generalist is filed under the name {GENERALIST_CITY!r}, not {entry.city!r}")
        if (
            not isinstance(cities, list)
            or not cities
            or not all(name_error("train city", c) is None for c in cities)
            or len(set(cities)) != len(cities)
        ):
            raise LibraryError(
                f"a generalist needs extra['train_cities'], its distinct training cities, not {cities!r}"
            )
    features = entry.features.as_dict() if hasattr(entry.features, "as_dict") else entry.features
    missing = [k for k in FEATURE_NAMES if not isinstance(features, dict) or k not in features]
    if missing:
        raise LibraryError(
            f"features of the {entry.city} model lack {', '.join(missing)} (pass CityFeatures.as_dict())"
        )
    claimed = {k: _plain(getattr(entry, k)) for k in ("seed", "t_adapt_episodes", "final_success", "final_regret")}
    entry = replace(entry, features={k: _plain(v) for k, v in features.items()}, **claimed)
    problem = _metric_problem(entry)
    if problem:
        raise LibraryError(f"the {entry.kind} model of {entry.city}: {problem}")
    network_shapes(entry.network)  # a declared, well-formed network
    return replace(entry, network=canonical_signature(entry.network))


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

    read_only: bool = False  # a store that refuses every write (a library on a read-only mount)

    def check_writable(self, what: str) -> None:
        """:class:`ReadOnlyLibrary` (one line) if this store refuses writes; ``what``: the write that
        would be refused, for the message ("cannot <what>"). Runs call it before they train."""
        if self.read_only:
            raise ReadOnlyLibrary(f"the model library is read-only: cannot {what}")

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

    def best_for_city(self, city: str, network: Optional[dict] = None) -> Optional[ModelEntry]:
        """The city's model to transfer from (see :func:`best_of`); with ``network``, among the
        models of that network only (a library never hands weights to another architecture)."""
        return best_of(of_network(self.list(kind="city", city=city), network))

    def similarity_entries(self, network: Optional[dict] = None) -> list[ModelEntry]:
        """The best entry of every city (kind "city"), for model selection; cities ordered by first
        entry; with ``network``, models of that network only."""
        by_city: dict[str, list[ModelEntry]] = {}
        for entry in of_network(self.list(kind="city"), network):
            by_city.setdefault(entry.city, []).append(entry)
        best = (best_of(entries) for entries in by_city.values())
        return [e for e in best if e is not None]

    def generalist(self, network: Optional[dict] = None, held_out: Optional[str] = None) -> Optional[ModelEntry]:
        """The newest generalist (kind "generalist") of ``network``; with ``held_out``, the newest
        of those whose training cities leave that city out (None if there is none)."""
        entries = of_network(self.list(kind="generalist"), network)
        if held_out is not None:
            entries = [e for e in entries if held_out not in e.extra.get("train_cities", [])]
        return entries[-1] if entries else None

    def fallback(self, network: Optional[dict] = None) -> Optional[ModelEntry]:
        """The newest M_G (kind "fallback") of ``network`` (None: of any network), or None."""
        if network is None:
            return self.latest("fallback")
        entries = of_network(self.list(kind="fallback"), network)
        return entries[-1] if entries else None
