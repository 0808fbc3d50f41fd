"""Request and response bodies of the O-RAN service (pydantic): they validate input, in-process
and over HTTP alike, and they give the OpenAPI document its schemas."""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import operator
import typing
from typing import Annotated, Any, Literal, Optional, Union

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    StringConstraints,
    TypeAdapter,
    ValidationError,
    model_validator,
)

from uav_tl.agent.config import NETWORKS
from uav_tl.cities.catalog import builtin_names
from uav_tl.cities.features import CityFeatures
from uav_tl.continual.config import CLConfig
from uav_tl.names import SAFE_NAME_PATTERN
from uav_tl.oran.errors import Invalid
from uav_tl.ranges import field_range
from uav_tl.transfer import ExperimentConfig

CityName = Annotated[str, StringConstraints(pattern=f"^{SAFE_NAME_PATTERN}$")]  # a city's name names files
EntityId = Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.~-]{0,127}$")]
ConfigKey = Annotated[str, StringConstraints(pattern=r"^[a-z_][a-z0-9_]*(\.[a-z_][a-z0-9_]*){0,4}$", max_length=100)]
Scalar = Union[bool, int, float, Annotated[str, StringConstraints(max_length=200)], None]
Override = Union[
    Scalar,
    Annotated[list[Union[bool, int, float, Annotated[str, StringConstraints(max_length=64)]]], Field(max_length=16)],
]


def _json_int(v):
    """JSON's integers: 3 and 3.0, not true or "3" (pydantic's lax mode would take those)."""
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        raise ValueError("Input should be an integer")
    if isinstance(v, numbers.Integral):
        return int(v)
    if not float(v).is_integer():
        raise ValueError("Input should be an integer")
    return int(v)


def _json_number(v):
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        raise ValueError("Input should be a number")
    return float(v)


def Int(**limits):  # noqa: N802 -- a type
    """An integer request field with ``limits`` (ge, le, ...): JSON numbers only."""
    return Annotated[int, Field(**limits), BeforeValidator(_json_int)]


def Number(**limits):  # noqa: N802 -- a type
    """A finite number request field with ``limits``: JSON numbers only."""
    return Annotated[float, Field(allow_inf_nan=False, **limits), BeforeValidator(_json_number)]


Unit = Number(ge=0.0, le=1.0)


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


# cities and decisions -------------------------------------------------------------------
class CityFeaturesIn(Strict):
    """The features a UAV reports for the city it enters (docs/method.md §4.1)."""

    area_m2: Number(gt=0, le=1e10) = Field(description="map (window) area, m^2")
    coverage: Unit = Field(description="share of 5 m grid cells on a building, in [0, 1]")
    mean_height: Number(ge=0, le=1e4) = Field(description="mean building height, m")
    max_height: Number(ge=0, le=1e4) = Field(description="tallest building, m")
    n_stations: Int(ge=0, le=100_000) = Field(description="ground base stations (O-DUs)")
    uav_altitude: Number(ge=0, le=1e5) = Field(description="flight altitude, m")

    def to_features(self) -> CityFeatures:
        return CityFeatures(
            self.area_m2, self.coverage, self.mean_height, self.max_height, self.n_stations, self.uav_altitude
        )

    @classmethod
    def of(cls, features: CityFeatures | dict | "CityFeaturesIn") -> "CityFeaturesIn":
        if isinstance(features, cls):
            return features
        return cls(**(features.as_dict() if isinstance(features, CityFeatures) else features))


class DecisionRequest(Strict):
    city: CityName = Field(description="the city the UAV enters (its own models are never a transfer source)")
    features: CityFeaturesIn
    top_k: Int(ge=0, le=100) = Field(10, description="how many candidates' scores to return, best first")


class ModelOut(BaseModel):
    """A library entry's metadata."""

    id: str
    city: str
    kind: str
    version: int
    strategy: str
    parent_id: Optional[str] = None
    seed: int = 0
    t_adapt_episodes: Optional[int] = None
    final_success: Optional[float] = None
    final_regret: Optional[float] = None
    features: dict[str, float]
    network: dict[str, Any] = {}
    created_at: float
    weights_sha256: str


class ScoreOut(BaseModel):
    id: str
    city: str
    score: float
    factors: dict[str, float]


class DecisionOut(BaseModel):
    """The selection xApp's decision: the model to start from (None: train from scratch) and why."""

    decision_id: str
    city: str
    created_at: float
    model: Optional[ModelOut]
    outcome: Literal["selected", "fallback", "best_match", "scratch", "generalist"]
    fallback: bool = Field(description="the best score was below tau, so the policy's fallback rule applied")
    best_score: Optional[float] = Field(description="the most similar candidate's score (None: no candidates)")
    tau: float
    weights: dict[str, float]
    weights_mode: Literal["hand", "learned"]
    fallback_rule: str
    selectable: str
    policy_type_id: int
    policy_instance_id: Optional[str] = Field(description="the A1 policy enforced (None: the default policy)")
    n_candidates: int
    scores: list[ScoreOut] = Field(description="the top_k candidates, best first")
    latency_ms: float = Field(description="time the Near-RT RIC took for this decision")
    budget_ms: float
    within_budget: bool


# A1 ------------------------------------------------------------------------------------
def _not_all_zero(schema: dict) -> None:
    """JSON schema of "not every weight is 0" (an absent weight is 0.2): some weight absent or > 0."""
    schema["anyOf"] = [
        alt
        for k in WEIGHT_NAMES
        for alt in ({"not": {"required": [k]}}, {"properties": {k: {"exclusiveMinimum": 0}}, "required": [k]})
    ]


WEIGHT_NAMES = ("height", "coverage", "uav_altitude", "map_size", "stations")  # = transfer.similarity.FACTORS


class HandWeights(Strict):
    """Hand-set similarity weights w_k, each in [0, 1], not all zero (the composite divides by their sum)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra=_not_all_zero)

    height: Unit = 0.2
    coverage: Unit = 0.2
    uav_altitude: Unit = 0.2
    map_size: Unit = 0.2
    stations: Unit = 0.2

    @model_validator(mode="after")
    def _not_all_zero(self) -> "HandWeights":
        if not any((self.height, self.coverage, self.uav_altitude, self.map_size, self.stations)):
            raise ValueError("similarity weights must not all be zero")
        return self


class ModelSelectionPolicy(Strict):
    """An instance of the model-selection policy type: how the Near-RT RIC picks a source model."""

    tau: Unit = Field(0.6, description="transfer only if the best similarity reaches tau (the paper: 0.6)")
    weights: Union[HandWeights, Literal["learned"]] = Field(
        default_factory=HandWeights,
        description='hand-set weights, or "learned": fitted on the library\'s transfer history',
    )
    fallback: Literal["mg", "best_match", "scratch", "generalist"] = Field(
        "mg",
        description="below tau: mg = the fallback model M_G (the paper), best_match = the most similar "
        "model anyway, scratch = no model (train from scratch), generalist = the newest generalist that "
        "never trained in the city (M_G if there is none)",
    )
    selectable: Literal["converged", "all"] = Field(
        "converged", description="which library models may be chosen: converged ones, or all"
    )


class PolicyTypeOut(BaseModel):
    policy_type_id: int
    name: str
    description: str
    create_schema: dict[str, Any]


class PolicyStatusOut(BaseModel):
    enforceStatus: Literal["ENFORCED", "NOT_ENFORCED"]
    enforceReason: Optional[Literal["SCOPE_NOT_APPLICABLE", "STATEMENT_NOT_APPLICABLE", "OTHER_REASON"]] = None
    detail: str = ""
    created_at: float
    updated_at: float


class PolicyInEffect(BaseModel):
    policy_type_id: int
    policy_instance_id: Optional[str]
    tau: float
    weights: dict[str, float]
    weights_mode: Literal["hand", "learned"]
    fallback: str
    selectable: str
    detail: str = ""


# Non-RT RIC ----------------------------------------------------------------------------
def _builtin_cities() -> tuple:
    return tuple(builtin_names())


JobCity = Literal[_builtin_cities()]  # jobs train in a city: a built-in one

# the TL rApp sets these itself (a TL job trains in its one city: cities=[...] is a generalist's run)
TL_RESERVED = ("city", "cities", "library", "strategy", "source", "resume", "seed")
CL_FIELDS = ("rounds", "local_episodes", "eval_every")  # CL job fields of their own


def _leaf_schema(tp, rng) -> Optional[dict]:
    """The JSON schema of one setting of type ``tp`` with allowed range ``rng`` (None: any)."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is Union:
        inner = [a for a in args if a is not type(None)]
        sub = _leaf_schema(inner[0], rng) if len(inner) == 1 else None
        return None if sub is None else {"anyOf": [sub, {"type": "null"}]}
    if origin in (list, typing.List):
        item = _leaf_schema(args[0], rng) if args else None
        return (
            None
            if item is None or "type" not in item or item["type"] == "array"
            else {"type": "array", "items": item, "maxItems": 16}
        )
    limits = rng.json_schema() if rng is not None else {}
    if tp is bool:
        return {"type": "boolean"}
    if tp in (int, float):
        return {"type": "integer" if tp is int else "number", **limits}
    if tp is str:
        return {"type": "string", **limits} if "enum" in limits else {"type": "string", "maxLength": 64}
    if dataclasses.is_dataclass(tp):
        return None  # nested: flattened by the caller
    return None


def config_keys(cls, prefix: str = "", reserved: tuple = ()) -> dict[str, dict]:
    """Dotted keys of a config dataclass with the JSON schema of each value (what an override may
    set), its limits those the dataclass declares (:mod:`uav_tl.ranges`)."""
    out: dict[str, dict] = {}
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        key = f"{prefix}{f.name}"
        if key.split(".")[0] in reserved:
            continue
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            out.update(config_keys(tp, key + ".", reserved))
            continue
        leaf = _leaf_schema(tp, field_range(f))
        if leaf is not None:
            out[key] = leaf
    return out


@functools.lru_cache(maxsize=2)
def override_keys(which: str) -> dict[str, dict]:
    """The settings a TL (``which="tl"``) or CL job may override, with the JSON schema of each."""
    if which == "tl":
        return config_keys(ExperimentConfig, reserved=TL_RESERVED)
    return {k: v for k, v in config_keys(CLConfig).items() if k not in CL_FIELDS}


def value_error(schema: dict, value) -> Optional[str]:
    """Why ``value`` does not fit ``schema`` (the subset :func:`config_keys` makes), or None."""
    if "anyOf" in schema:
        errors = [value_error(alt, value) for alt in schema["anyOf"]]
        return None if any(e is None for e in errors) else errors[0]
    t = schema.get("type")
    if t == "null":
        return None if value is None else "should be null"
    if t == "boolean":
        return None if isinstance(value, bool) else "should be a boolean"
    if t in ("integer", "number"):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"should be {'an integer' if t == 'integer' else 'a number'}"
        if t == "integer" and isinstance(value, float) and not value.is_integer():
            return "should be an integer"
        if not math.isfinite(value):
            return "should be a finite number"
        for key, ok, word in (
            ("minimum", operator.ge, ">="),
            ("exclusiveMinimum", operator.gt, ">"),
            ("maximum", operator.le, "<="),
            ("exclusiveMaximum", operator.lt, "<"),
        ):
            if key in schema and not ok(value, schema[key]):
                return f"should be {word} {schema[key]}"
        return None
    if t == "string":
        if not isinstance(value, str):
            return "should be a string"
        if "enum" in schema and value not in schema["enum"]:
            return f"should be one of {', '.join(schema['enum'])}"
        return (
            None
            if len(value) <= schema.get("maxLength", 10**9)
            else f"should be at most {schema['maxLength']} characters"
        )
    if t == "array":
        if not isinstance(value, list):
            return "should be a list"
        return next((f"[{i}] {e}" for i, v in enumerate(value) if (e := value_error(schema["items"], v))), None)
    return None


def _overrides_schema(which: str):
    def extra(schema: dict) -> None:  # built when the OpenAPI document is, so importing this module stays cheap
        keys = override_keys(which)
        schema.clear()
        schema.update({"type": "object", "properties": keys, "additionalProperties": False, "maxProperties": 50})

    return extra


class TLJobRequest(Strict):
    """Fine-tune a model for ``city`` (a built-in city) and store it in the library.

    The source is ``source_id`` (a library entry), or the model of decision ``decision_id``, or,
    with neither, what the Near-RT RIC decides for the city now (under the policy in effect)."""

    city: JobCity
    decision_id: Optional[EntityId] = None
    source_id: Optional[EntityId] = None
    episodes: Optional[Int(ge=1, le=1_000_000)] = Field(
        None, description="training budget (default: the strategy's, as on the command line)"
    )
    max_wall_s: Optional[Number(ge=0, le=30 * 86400)] = Field(
        None, description="wall-clock budget in s (0 or None: none)"
    )
    seed: Int(ge=0, le=2**31 - 1) = Field(0)
    overrides: dict[ConfigKey, Override] = Field(
        default_factory=dict,
        max_length=50,
        json_schema_extra=_overrides_schema("tl"),
        description='ExperimentConfig settings by dotted key, e.g. {"train.num_envs": 16}',
    )

    model_config = ConfigDict(extra="forbid", json_schema_extra={"not": {"required": ["decision_id", "source_id"]}})

    @model_validator(mode="before")
    @classmethod
    def _one_source(cls, data):
        if isinstance(data, dict) and "decision_id" in data and "source_id" in data:
            raise ValueError("give decision_id or source_id, not both")
        return data


class CLJobRequest(Strict):
    """Fold ``city``'s newest model into M_G (similarity-weighted federated averaging, docs/method.md §5)."""

    city: JobCity
    rounds: Int(ge=1, le=1_000_000) = Field(1000, description="federated rounds (the paper: 1000)")
    local_episodes: Int(ge=1, le=100_000) = Field(10)
    eval_every: Int(ge=1, le=1_000_000) = Field(100)
    seed: Int(ge=0, le=2**31 - 1) = Field(0)
    overrides: dict[ConfigKey, Override] = Field(
        default_factory=dict,
        max_length=50,
        json_schema_extra=_overrides_schema("cl"),
        description='other CLConfig settings, e.g. {"num_envs": 8}',
    )


class JobOut(BaseModel):
    id: str
    kind: Literal["tl", "cl"]
    state: Literal["queued", "running", "done", "failed"]
    params: dict[str, Any]
    attempts: int
    max_attempts: int
    error: Optional[str] = None
    result: Optional[dict[str, Any]] = None
    log: str = ""
    created_at: float
    started_at: Optional[float] = None
    finished_at: Optional[float] = None
    updated_at: float


def _registered_network(kind):
    """A network kind registered in :data:`uav_tl.agent.config.NETWORKS` (``agent.network``), when
    the request is validated: the built-in mlp, cnn, vin and twin_correction, and any a plugin registers."""
    if not isinstance(kind, str) or kind not in NETWORKS:
        raise ValueError(f"unknown network kind {kind!r} (available: {', '.join(NETWORKS.names())})")
    return kind


def _network_kinds_schema(schema: dict) -> None:
    schema["enum"] = list(NETWORKS.names())  # what is registered when the schema is written


SignatureKey = Annotated[str, StringConstraints(pattern=r"^[a-z_][a-z0-9_]{0,31}$")]
SignatureValue = Union[
    bool,
    Annotated[int, Field(ge=-(2**31), le=2**31)],
    Annotated[float, Field(allow_inf_nan=False, ge=-1e9, le=1e9)],
    Annotated[str, StringConstraints(max_length=64)],
    Annotated[list[Annotated[int, Field(ge=0, le=65_536)]], Field(max_length=16)],
]


class NetworkSignature(Strict):
    """A model's signature (:mod:`uav_tl.agent.network`): its ``kind``, one of the networks
    registered in ``NETWORKS`` (the Q-networks ``mlp``, the default, ``cnn``, ``vin``; the mapping
    learner's ``twin_correction``, :mod:`uav_tl.agent.correction`; and any a plugin adds), and
    what it is built from. The keys of the built-in networks are declared here with their bounds;
    a plugin network's own keys are taken as small numbers, flags, names or lists of sizes. Whether
    the whole describes a network is the network's own check (``from_signature``): a signature that
    describes none, or weights that do not fit it, are a 422."""

    model_config = ConfigDict(extra="allow")

    kind: Annotated[str, BeforeValidator(_registered_network)] = Field(
        "mlp", json_schema_extra=_network_kinds_schema, description="a registered network (agent.network)"
    )
    # every Q-network's (twin_correction, the mapping learner's model, has none of them)
    obs_dim: Optional[Int(ge=1, le=65_536)] = None
    hidden: Optional[list[Int(ge=1, le=65_536)]] = Field(None, min_length=1, max_length=8)
    n_actions: Optional[Int(ge=1, le=1024)] = None
    patch_size: Optional[Int(ge=1, le=64)] = Field(None, description="cnn, vin: side of the map patch or crop")
    channels: Optional[list[Int(ge=1, le=1024)]] = Field(None, min_length=1, max_length=8, description="cnn, vin")
    in_channels: Optional[Int(ge=1, le=64)] = Field(
        None, description="cnn over the crop: its image channels (2, or 5 with the coarse view)"
    )
    iterations: Optional[Int(ge=1, le=10_000)] = Field(None, description="vin: Bellman updates per forward pass")
    cell_m: Optional[Number(gt=0, le=10_000)] = Field(None, description="vin: metres between the crop's points")
    scalars: Optional[Int(ge=1, le=1024)] = Field(None, description="vin: scalar features before the crop")
    position_features: Optional[Int(ge=0, le=64)] = Field(None, description="vin: position wavelengths")
    n_features: Optional[Int(ge=1, le=64)] = Field(None, description="twin_correction: per-cell features")

    @model_validator(mode="after")
    def _plugin_keys_are_small(self) -> "NetworkSignature":
        extra = self.model_extra or {}
        if len(extra) > 16:
            raise ValueError(f"a network signature has at most 16 keys of its own, not {len(extra)}")
        for key, value in extra.items():
            for adapter, what in ((_SIGNATURE_KEY, "key"), (_SIGNATURE_VALUE, "value")):
                try:
                    adapter.validate_python(key if what == "key" else value, strict=True)
                except ValidationError:
                    raise ValueError(
                        f"network signature {what} {key!r}: a name of lower-case letters, digits and '_' with a "
                        "small number, a flag, a short name or a list of sizes"
                    ) from None
        return self


_SIGNATURE_KEY, _SIGNATURE_VALUE = TypeAdapter(SignatureKey), TypeAdapter(SignatureValue)


class ModelUpload(Strict):
    """A model trained elsewhere, to be added to the library: metadata plus safetensors weights (base64)."""

    city: CityName
    kind: Literal["city", "fallback", "generalist"] = "city"
    train_cities: Optional[list[CityName]] = Field(
        None, min_length=1, max_length=64, description="generalist (and only it): the cities it trained over"
    )
    features: CityFeaturesIn
    network: NetworkSignature
    weights_safetensors_b64: str = Field(min_length=1, description="the Q-network's state_dict as safetensors, base64")
    seed: Int(ge=0, le=2**31 - 1) = Field(0)
    strategy: Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9_.-]{1,32}$")] = "upload"
    parent_id: Optional[EntityId] = None
    t_adapt_episodes: Optional[Int(ge=0, le=10**9)] = Field(None)
    final_success: Optional[Unit] = None
    final_regret: Optional[Number(ge=0, le=1e6)] = Field(None)

    @model_validator(mode="after")
    def _generalist_has_its_cities(self) -> "ModelUpload":
        if (self.kind == "generalist") != (self.train_cities is not None):
            raise ValueError("train_cities is given with kind generalist, and only with it")
        if self.train_cities is not None and len(set(self.train_cities)) != len(self.train_cities):
            raise ValueError("train_cities names a city twice")
        return self


# service -------------------------------------------------------------------------------
class StatsOut(BaseModel):
    decisions: int
    breaches: int
    budget_ms: float
    p50_ms: Optional[float]
    p99_ms: Optional[float]
    max_ms: Optional[float]
    window: int = Field(description="decisions the percentiles are over (the most recent)")
    candidates: int
    library_refreshes: int
    dispatches: int


class HealthOut(BaseModel):
    status: Literal["ok"]
    library: str
    models: int
    jobs: dict[str, int]
    policy: PolicyInEffect
    decisions: int
    breaches: int


def describe_errors(errors: list[dict], drop_prefix: tuple = ()) -> str:
    """One line out of pydantic's (or FastAPI's) error list: ``body.tau: Input should be ...; ...``."""
    parts = []
    for e in errors[:5]:
        loc = [str(p) for p in e.get("loc", ())]
        if drop_prefix and tuple(loc[: len(drop_prefix)]) == drop_prefix:
            loc = loc[len(drop_prefix) :]
        msg = str(e.get("msg", "invalid")).replace("\n", " ").removeprefix("Value error, ")
        parts.append(f"{'.'.join(loc)}: {msg}" if loc else msg)
    more = f" (and {len(errors) - 5} more)" if len(errors) > 5 else ""
    return "; ".join(parts) + more


def parse(model: type[BaseModel], data: Any) -> BaseModel:
    """``model`` validated from ``data`` (a model instance passes through); Invalid with one line otherwise."""
    if isinstance(data, model):
        return data
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise Invalid(f"invalid {model.__name__}: {describe_errors(err.errors())}") from None
