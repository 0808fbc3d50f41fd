"""Q-networks: a shared trunk and dueling heads, Q(s, a) = V(s) + A(s, a) - mean_a A(s, a).

Two trunks are registered in :data:`NETWORKS` (``agent.network``):

* ``mlp`` (:class:`DuelingQNetwork`, the default): fully connected layers over the whole
  observation, whatever the observation mode;
* ``cnn`` (:class:`PatchCnnQNetwork`): for ``env.obs_mode=patch``, TorchRL's ``ConvNet`` reads
  the k x k patch of the map around the UAV as an image and TorchRL's ``MLP`` joins its
  features with the position and target features; for ``env.obs_mode=crop`` it reads the
  two-channel metric crop (psi, off-map mask) with strided convolutions.

A network is described by its **signature** (a small dict of numbers and strings): what a
checkpoint, a library entry or a dispatched model must match to be loaded, and all that is
needed to build the network again (:func:`build_network`). An MLP's signature is
``{"obs_dim", "hidden", "n_actions"}``; every other network adds ``"kind"``.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence

import torch
from torch import nn
from torchrl.modules import MLP, ConvNet

from uav_tl.agent.config import NETWORKS
from uav_tl.env.dynamics import image_layout


class SignatureError(ValueError):
    """A network signature that no registered network can be built from."""


class DuelingQ(nn.Module):
    """``trunk`` (the shared layers, frozen by fine-tuning recipes) then the value and advantage heads."""

    kind = ""

    def __init__(self, trunk: nn.Module, width: int, n_actions: int):
        super().__init__()
        self.trunk = trunk
        self.value = nn.Linear(width, 1)
        self.advantage = nn.Linear(width, n_actions)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        z = self.trunk(obs)
        adv = self.advantage(z)
        return self.value(z) + adv - adv.mean(-1, keepdim=True)

    def signature(self) -> dict:  # pragma: no cover - every network defines its own
        raise NotImplementedError

    @classmethod
    def signature_for(cls, agent_cfg, obs_dim: int, patch_size: int, n_actions: int) -> dict:
        """The signature of the network ``agent_cfg`` builds for this observation."""
        raise NotImplementedError  # pragma: no cover

    @classmethod
    def from_signature(cls, sig: dict) -> "DuelingQ":
        raise NotImplementedError  # pragma: no cover


def _positive(v) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, bool) and v >= 1


def _check(sig: dict, ints: Sequence[str], lists: Sequence[str], kind: str, may_be_empty: Sequence[str] = ()) -> None:
    keys = {*ints, *lists}
    if set(sig) - {"kind"} != keys:
        raise SignatureError(
            f"the {kind} network signature {sig} must have exactly the keys {', '.join(sorted(keys))} (and kind)"
        )
    bad = [k for k in ints if not _positive(sig[k])]
    bad += [
        k
        for k in lists
        if not isinstance(sig[k], (list, tuple)) or not (sig[k] or k in may_be_empty) or not all(map(_positive, sig[k]))
    ]
    if bad:
        raise SignatureError(f"the network signature {sig}: {', '.join(bad)} must be positive integers")


class DuelingQNetwork(DuelingQ):
    """Fully connected trunk over the observation vector."""

    kind = "mlp"

    def __init__(self, obs_dim: int, n_actions: int, hidden: Sequence[int] = (128, 128)):
        self.obs_dim, self.n_actions, self.hidden = int(obs_dim), int(n_actions), tuple(int(h) for h in hidden)
        layers, width = [], self.obs_dim
        for h in self.hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        super().__init__(nn.Sequential(*layers), width, self.n_actions)

    def signature(self) -> dict:
        return {"obs_dim": self.obs_dim, "hidden": list(self.hidden), "n_actions": self.n_actions}

    @classmethod
    def signature_for(cls, agent_cfg, obs_dim: int, patch_size: int, n_actions: int) -> dict:
        return {"obs_dim": int(obs_dim), "hidden": [int(h) for h in agent_cfg.hidden], "n_actions": int(n_actions)}

    @classmethod
    def from_signature(cls, sig: dict) -> "DuelingQNetwork":
        _check(sig, ("obs_dim", "n_actions"), ("hidden",), "mlp", may_be_empty=("hidden",))
        return cls(sig["obs_dim"], sig["n_actions"], sig["hidden"])


class PatchTrunk(nn.Module):
    """The last ``in_channels * patch_size**2`` features as an image through a ConvNet, its features
    concatenated with the others (position and target offsets) through an MLP.

    One channel (``obs_mode=patch``): 3 x 3 convolutions of stride 1 that keep the patch's size.
    Several (``obs_mode=crop``: psi and the off-map mask): 3 x 3 convolutions of stride 2, each
    halving the side (31 -> 16 -> 8 with two layers), so a large crop stays cheap."""

    def __init__(
        self, obs_dim: int, patch_size: int, channels: Sequence[int], hidden: Sequence[int], in_channels: int = 1
    ):
        super().__init__()
        self.k, self.c = patch_size, in_channels
        self.n_other = obs_dim - in_channels * patch_size * patch_size
        stride = 1 if in_channels == 1 else 2
        self.conv = ConvNet(
            in_features=in_channels,
            num_cells=list(channels),
            kernel_sizes=3,
            strides=stride,
            paddings=1,
            activation_class=nn.ReLU,
        )
        side = patch_size
        for _ in channels:  # same padding: stride 1 keeps the side, stride 2 halves it (rounding up)
            side = (side - 1) // stride + 1
        conv_out = channels[-1] * side * side
        self.mlp = MLP(
            in_features=conv_out + self.n_other,
            out_features=hidden[-1],
            num_cells=list(hidden[:-1]),
            activation_class=nn.ReLU,
            activate_last_layer=True,
        )

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        lead = obs.shape[:-1]
        patch = obs[..., self.n_other :].reshape(-1, self.c, self.k, self.k)
        image = self.conv(patch).reshape(*lead, -1)
        return self.mlp(torch.cat([obs[..., : self.n_other], image], -1))


class PatchCnnQNetwork(DuelingQ):
    """Dueling Q-network that reads the map around the UAV with convolutions: the psi patch
    (``obs_mode=patch``) or the two-channel metric crop (``obs_mode=crop``, psi and off-map mask).

    A crop network's signature adds ``in_channels`` (2); a patch network's has none (one channel),
    as it always had."""

    kind = "cnn"

    def __init__(
        self,
        obs_dim: int,
        n_actions: int,
        patch_size: int,
        channels: Sequence[int] = (16, 32),
        hidden: Sequence[int] = (128,),
        in_channels: int | None = None,
    ):
        self.obs_dim, self.n_actions, self.patch_size = int(obs_dim), int(n_actions), int(patch_size)
        self.channels, self.hidden = tuple(int(c) for c in channels), tuple(int(h) for h in hidden)
        self.in_channels = None if in_channels is None else int(in_channels)
        c = self.in_channels or 1
        if self.patch_size < 1 or self.obs_dim <= c * self.patch_size**2:
            raise SignatureError(
                f"the cnn network reads a map patch: it needs env.obs_mode=patch or crop (observation of "
                f"{obs_dim} features, patch size {patch_size}, {c} channel(s))"
            )
        trunk = PatchTrunk(self.obs_dim, self.patch_size, self.channels, self.hidden, c)
        super().__init__(trunk, self.hidden[-1], self.n_actions)

    def signature(self) -> dict:
        sig = {
            "kind": self.kind,
            "obs_dim": self.obs_dim,
            "patch_size": self.patch_size,
            "channels": list(self.channels),
            "hidden": list(self.hidden),
            "n_actions": self.n_actions,
        }
        if self.in_channels is not None:
            sig["in_channels"] = self.in_channels
        return sig

    @classmethod
    def signature_for(cls, agent_cfg, obs_dim: int, patch_size: int, n_actions: int) -> dict:
        if not patch_size:
            raise SignatureError(
                "agent.network=cnn reads the map around the UAV: set env.obs_mode=patch (or env.obs_mode=crop)"
            )
        sig = {
            "kind": cls.kind,
            "obs_dim": int(obs_dim),
            "patch_size": int(patch_size),
            "channels": [int(c) for c in agent_cfg.channels],
            "hidden": [int(h) for h in agent_cfg.hidden],
            "n_actions": int(n_actions),
        }
        _, in_channels = image_layout(int(obs_dim), int(patch_size))
        if in_channels > 1:  # a crop (uav_tl.env.dynamics.obs_layout)
            sig["in_channels"] = in_channels
        return sig

    @classmethod
    def from_signature(cls, sig: dict) -> "PatchCnnQNetwork":
        ints = ("obs_dim", "patch_size", "n_actions") + (("in_channels",) if "in_channels" in sig else ())
        _check(sig, ints, ("channels", "hidden"), "cnn")
        return cls(
            sig["obs_dim"], sig["n_actions"], sig["patch_size"], sig["channels"], sig["hidden"], sig.get("in_channels")
        )


def signature_kind(sig) -> str:
    if not isinstance(sig, dict) or not sig:
        raise SignatureError(f"a network signature must be a non-empty dict, got {sig!r}")
    kind = sig.get("kind", "mlp")
    if kind not in NETWORKS:
        raise SignatureError(f"unknown network kind {kind!r} (available: {', '.join(NETWORKS.names())})")
    return kind


def build_network(sig: dict) -> DuelingQ:
    """The (freshly initialised) network a signature describes; :class:`SignatureError` if it describes none."""
    return NETWORKS.get(signature_kind(sig)).from_signature(sig)


def canonical_signature(sig: dict) -> dict:
    """The signature as its network writes it (e.g. ``kind: mlp`` dropped, numbers as ints)."""
    with torch.device("meta"):
        return build_network(sig).signature()


def describe_signature(sig) -> str:
    """One line for messages: ``mlp 33 -> [128, 128] -> 4``, ``cnn 33 (5x5 patch, [16, 32]) -> [128] -> 4``
    or ``cnn 1928 (31x31 crop of 2 channels, channels [16, 32]) -> [128] -> 4``."""
    if not isinstance(sig, dict) or not sig:
        return "of unknown shape"
    kind = sig.get("kind", "mlp")
    k = sig.get("patch_size")
    image = f"crop of {sig['in_channels']} channels" if "in_channels" in sig else "patch"
    extra = f" ({k}x{k} {image}, channels {sig.get('channels')})"
    return (
        f"{kind} {sig.get('obs_dim')}{extra if kind == 'cnn' else ''} -> {sig.get('hidden')} -> {sig.get('n_actions')}"
    )
