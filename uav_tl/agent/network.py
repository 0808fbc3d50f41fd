"""Q-networks: a shared trunk and dueling heads, Q(s, a) = V(s) + A(s, a) - mean_a A(s, a), and
one that plans.

Three networks are registered in :data:`NETWORKS` (``agent.network``):

* ``mlp`` (:class:`DuelingQNetwork`, the default): fully connected layers over the whole
  observation, whatever the observation mode;
* ``cnn`` (:class:`PatchCnnQNetwork`): for ``env.obs_mode=patch``, TorchRL's ``ConvNet`` reads
  the k x k patch of the map around the UAV as an image and TorchRL's ``MLP`` joins its
  features with the position and target features; for ``env.obs_mode=crop`` it reads the
  two-channel metric crop (psi, off-map mask) with strided convolutions;
* ``vin`` (:class:`ValueIterationQNetwork`): for ``env.obs_mode=crop`` with one point per move,
  value iteration over the crop with a learned cost per point; Q is the state value minus the
  planned cost of each move. :func:`crop_planner` is the same with the world's own costs.

A network is described by its **signature** (a small dict of numbers and strings): what a
checkpoint, a library entry or a dispatched model must match to be loaded, and all that is
needed to build the network again (:func:`build_network`). An MLP's signature is
``{"obs_dim", "hidden", "n_actions"}``; every other network adds ``"kind"``.
"""

from __future__ import annotations

import copy
import inspect
import json
import math
import numbers
from collections.abc import Sequence

import torch
from torch import nn
from torchrl.modules import MLP, ConvNet

from uav_tl.agent.config import NETWORKS, AgentConfig
from uav_tl.env.dynamics import (
    CROP_CHANNELS,
    CROP_SCALARS,
    MOVES,
    OBS_SCALE_M,
    image_layout,
    obs_dim_of,
    obs_layout,
    position_encoding,
)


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
    def signature_for(cls, agent_cfg, obs_dim: int, patch_size: int, n_actions: int, env=None) -> dict:
        """The signature of the network ``agent_cfg`` builds for this observation (``env``: the world's
        config, for networks that depend on more than the observation's layout)."""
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
    def signature_for(cls, agent_cfg, obs_dim: int, patch_size: int, n_actions: int, env=None) -> dict:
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
    def signature_for(cls, agent_cfg, obs_dim: int, patch_size: int, n_actions: int, env=None) -> dict:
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


BIG = 1.0e4  # the value of a point the plan cannot enter (off the map) or not yet reached


class CostMap(nn.Module):
    """The learned cost of entering each point of the crop: TorchRL's ``ConvNet`` of 1 x 1
    convolutions over what the point reads (psi, off-map mask), then one more to a positive cost.
    Each point's cost depends on that point alone, so it is the same function on every map."""

    def __init__(self, in_channels: int, channels: Sequence[int]):
        super().__init__()
        self.conv = ConvNet(
            in_features=in_channels,
            num_cells=list(channels),
            kernel_sizes=1,
            strides=1,
            paddings=0,
            activation_class=nn.ReLU,
            aggregator_class=None,  # keep the image: one cost per point
        )
        self.out = nn.Conv2d(channels[-1], 1, 1)
        nn.init.zeros_(self.out.weight)
        nn.init.constant_(self.out.bias, math.log(math.e - 1.0))  # softplus: every point costs 1 at first

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return nn.functional.softplus(self.out(self.conv(image))).squeeze(-3) + 1e-3


class ValueIterationQNetwork(DuelingQ):
    """A Q-network that plans: value iteration over the crop around the UAV, with a learned cost.

    For ``env.obs_mode=crop`` whose points lie one move apart (``env.crop_cell_m`` = the step length):
    the crop is a grid of the world's own moves (north, south, east, west), so the network can look
    ahead along it. Per observation:

    1. each on-map point gets a learned cost of entering it (:class:`CostMap`, from its psi and mask);
    2. the points within one move of the target (the world's goal) are worth 0; the on-map points on
       the crop's edge may end the plan there at a learned cost per move still left to the target,
       ``a * (mean cost in view) + b`` times their remaining moves (the unseen rest of the route);
    3. ``iterations`` Bellman updates V(x) = min(exit(x), min over the moves of cost(x') + V(x'))
       (off-map points cannot be entered, as the world's fence refuses the move);
    4. ``Q(s, a) = value(s) - kappa * (cost(x_a) + V(x_a))`` for the point x_a each move leads to
       (a move off the map stays: the UAV's own point), with ``value`` an MLP over the target offset
       (the shaped reward's potential) and ``kappa`` > 0 learned.

    What is learned is the cost map, the cost of the unseen remainder, the scale and the state
    value; the moves, the goal and the fence are the world's, built in. The greedy action is the
    first move of the cheapest route under the learned costs, so the network reads any map the
    same way. ``trunk`` (frozen by fine-tuning recipes) is the cost map and the remainder's cost."""

    kind = "vin"

    def __init__(
        self,
        obs_dim: int,
        n_actions: int,
        patch_size: int,
        channels: Sequence[int] = (16, 16),
        hidden: Sequence[int] = (64, 64),
        iterations: int = 30,
        cell_m: float = 20.0,
        scalars: int = CROP_SCALARS,
        position_features: int = 0,
    ):
        nn.Module.__init__(self)
        self.obs_dim, self.n_actions, self.patch_size = int(obs_dim), int(n_actions), int(patch_size)
        self.channels, self.hidden = tuple(int(c) for c in channels), tuple(int(h) for h in hidden)
        self.iterations, self.cell_m = int(iterations), float(cell_m)
        self.scalars, self.position_features = int(scalars), int(position_features)
        n_scalars, in_channels = self.scalars, CROP_CHANNELS
        if (
            self.obs_dim != n_scalars + CROP_CHANNELS * self.patch_size**2
            or n_scalars < CROP_SCALARS + (2 if self.position_features else 0)
            or n_actions != len(MOVES)
        ):
            raise SignatureError(
                f"the vin network plans over the crop: it needs env.obs_mode=crop without a coarse view "
                f"(observation of {obs_dim} features, {n_scalars} scalars, crop side {patch_size}) and the "
                f"{len(MOVES)} moves"
            )
        # a per-city learner's cost map may also read where each point lies (env.position_features):
        # sin and cos of its position at that many wavelengths, so it can remember one city's truth
        in_channels += 4 * self.position_features
        self.trunk = nn.ModuleDict({"cost": CostMap(in_channels, self.channels), "remainder": nn.Linear(1, 1)})
        nn.init.constant_(self.trunk["remainder"].weight, math.log(math.e - 1.0))  # a = 1
        nn.init.constant_(self.trunk["remainder"].bias, -4.0)  # b ~ 0
        self.value = MLP(in_features=n_scalars, out_features=1, num_cells=list(self.hidden), activation_class=nn.ReLU)
        self.log_kappa = nn.Parameter(torch.tensor(math.log(0.1)))
        k, h = self.patch_size, self.patch_size // 2
        grid = (torch.arange(k, dtype=torch.float32) - h) * self.cell_m
        gy, gx = torch.meshgrid(grid, grid, indexing="ij")  # rows south to north, columns west to east
        edge = torch.ones(k, k, dtype=torch.bool)
        edge[1:-1, 1:-1] = False
        # contiguous copies: meshgrid's are expanded views, which TorchRL's parameter snapshots of the
        # loss (from_module, every buffer included) cannot be loaded back into on resume
        self.register_buffer("point_x", gx.contiguous(), persistent=False)
        self.register_buffer("point_y", gy.contiguous(), persistent=False)
        self.register_buffer("edge", edge, persistent=False)

    def plan(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(cost, exit, V)``, each ``[B, k, k]``, of observations ``[B, obs_dim]``: what each point
        costs to enter, what ending the plan there costs (0 at the goal, the remainder's cost on the
        edge, BIG elsewhere) and the planned cost from it, without gradient."""
        k = self.patch_size
        off = obs[:, :2] * OBS_SCALE_M  # the target's offset in metres
        image = obs[:, self.scalars :].reshape(-1, CROP_CHANNELS, k, k)
        off_map = image[:, 1] > 0.5
        features = image
        if self.position_features:  # where each point lies: the UAV's position plus the point's offset
            pos = obs[:, CROP_SCALARS : CROP_SCALARS + 2] * OBS_SCALE_M
            points = torch.stack([pos[:, 0, None, None] + self.point_x, pos[:, 1, None, None] + self.point_y], -1)
            enc = position_encoding(torch, points, self.position_features)  # [B, k, k, 4F]
            features = torch.cat([image, enc.permute(0, 3, 1, 2)], 1)
        cost = self.trunk["cost"](features).masked_fill(off_map, BIG)
        dx = off[:, 0, None, None] - self.point_x
        dy = off[:, 1, None, None] - self.point_y
        goal = (dx * dx + dy * dy <= (self.cell_m + 1e-3) ** 2) & ~off_map
        moves_left = ((dx.abs() + dy.abs()) / self.cell_m - 1.0).clamp(min=0.0)
        seen = (~off_map).to(cost.dtype)
        mean_cost = (cost * seen).sum((-2, -1)) / seen.sum((-2, -1)).clamp(min=1.0)
        rest = self.trunk["remainder"]
        per_move = nn.functional.softplus(rest.weight[0, 0]) * mean_cost + nn.functional.softplus(rest.bias[0])
        exit_cost = torch.where(self.edge & ~off_map, per_move[:, None, None] * moves_left, BIG)
        exit_cost = exit_cost.masked_fill(goal, 0.0)
        with torch.no_grad():
            c, e = cost.detach(), exit_cost.detach()
            ahead = torch.full((len(c), k + 2, k + 2), BIG, dtype=c.dtype, device=c.device)
            inner = ahead[:, 1:-1, 1:-1]
            v = e.clone()
            for i in range(self.iterations):
                torch.add(c, v, out=inner)
                best = torch.minimum(
                    torch.minimum(ahead[:, 2:, 1:-1], ahead[:, :-2, 1:-1]),
                    torch.minimum(ahead[:, 1:-1, 2:], ahead[:, 1:-1, :-2]),
                )
                new = torch.minimum(e, best)
                if i % 8 == 7 and torch.equal(new, v):
                    break
                v = new
        return cost, exit_cost, v

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        lead = obs.shape[:-1]
        obs = obs.reshape(-1, self.obs_dim)
        cost, exit_cost, v = self.plan(obs)
        k, h = self.patch_size, self.patch_size // 2
        # the point each move leads to: north (row + 1), south, east (column + 1), west (MOVES);
        # off the map the fence keeps the UAV on its own point
        to = torch.tensor([(h + 1) * k + h, (h - 1) * k + h, h * k + h + 1, h * k + h - 1], device=obs.device)
        to = to.expand(len(obs), -1)
        flat_cost = cost.reshape(len(obs), -1)
        to = torch.where(flat_cost.detach().gather(1, to) >= BIG, h * k + h, to)
        if torch.is_grad_enabled() and cost.requires_grad:
            route = self.route_cost(flat_cost, exit_cost.reshape(len(obs), -1), v.reshape(len(obs), -1), to)
        else:
            route = (flat_cost + v.reshape(len(obs), -1)).gather(1, to)
        q = self.value(obs[:, : self.scalars]) - self.log_kappa.exp() * route.clamp(max=BIG)
        return q.reshape(*lead, self.n_actions)

    def route_cost(self, cost: torch.Tensor, exit_cost: torch.Tensor, v: torch.Tensor, start: torch.Tensor):
        """``[B, A]``: cost(x) + V(x) from each start point, as the sum of the learned costs along the
        planned route and the cost of ending it, so that the gradient reaches every point of the
        route (the value iteration ran without gradient; the min's gradient is the argmin route's)."""
        k = self.patch_size
        with torch.no_grad():
            ahead = torch.nn.functional.pad((cost + v).reshape(-1, k, k), (1, 1, 1, 1), value=BIG)
            nb = torch.stack(
                [ahead[:, 2:, 1:-1], ahead[:, :-2, 1:-1], ahead[:, 1:-1, 2:], ahead[:, 1:-1, :-2]], -1
            ).reshape(len(cost), k * k, 4)
            best, move = nb.min(-1)
            stop = exit_cost <= best  # the plan ends here (the goal, or the edge and on)
            step = torch.tensor([k, -k, 1, -1], device=cost.device)
            nxt = torch.arange(k * k, device=cost.device) + step[move]
            nxt = torch.where(stop, torch.arange(k * k, device=cost.device), nxt)
            points, at = [start], start
            for _ in range(self.iterations):
                at = nxt.gather(1, at)
                points.append(at)
            points = torch.stack(points, 0)  # [T + 1, B, A]
            moving = torch.ones_like(points, dtype=torch.bool)
            moving[1:] = points[1:] != points[:-1]
        b = torch.arange(len(cost), device=cost.device)[None, :, None]
        along = (cost[b, points] * moving).sum(0)  # the start point's own cost, then each move's
        return along + exit_cost[b[0], points[-1]]

    def signature(self) -> dict:
        sig = {
            "kind": self.kind,
            "obs_dim": self.obs_dim,
            "patch_size": self.patch_size,
            "channels": list(self.channels),
            "hidden": list(self.hidden),
            "iterations": self.iterations,
            "cell_m": self.cell_m,
            "n_actions": self.n_actions,
        }
        return {**sig, **_vin_layout(self.scalars, self.position_features)}

    @classmethod
    def signature_for(cls, agent_cfg, obs_dim: int, patch_size: int, n_actions: int, env=None) -> dict:
        if env is None or env.obs_mode != "crop" or env.crop_coarse_m > 0:
            raise SignatureError(
                "agent.network=vin plans over the crop around the UAV: set env=crop (env.obs_mode=crop, no coarse view)"
            )
        if not math.isclose(env.crop_cell_m, env.step_length, rel_tol=1e-9):
            raise SignatureError(
                f"agent.network=vin plans one move per crop point: env.crop_cell_m ({env.crop_cell_m:g} m) must "
                f"equal the step length, env.speed x env.step_time ({env.step_length:g} m)"
            )
        scalars, _, _ = obs_layout(
            "crop", 0, env.crop_cells, 0.0, env.measurements, getattr(env, "position_features", 0)
        )
        return {
            "kind": cls.kind,
            "obs_dim": int(obs_dim),
            "patch_size": int(patch_size),
            "channels": [int(c) for c in agent_cfg.channels],
            "hidden": [int(h) for h in agent_cfg.hidden],
            "iterations": int(agent_cfg.plan_iterations),
            "cell_m": float(env.crop_cell_m),
            "n_actions": int(n_actions),
            **_vin_layout(scalars, getattr(env, "position_features", 0)),
        }

    @classmethod
    def from_signature(cls, sig: dict) -> "ValueIterationQNetwork":
        cell = sig.get("cell_m")
        if not isinstance(cell, numbers.Real) or isinstance(cell, bool) or not cell > 0:
            raise SignatureError(f"the vin network signature {sig}: cell_m must be a positive number of metres")
        optional = tuple(k for k in ("scalars", "position_features") if k in sig)
        _check(
            {k: v for k, v in sig.items() if k != "cell_m"},
            ("obs_dim", "patch_size", "iterations", "n_actions", *optional),
            ("channels", "hidden"),
            "vin",
        )
        return cls(
            sig["obs_dim"],
            sig["n_actions"],
            sig["patch_size"],
            sig["channels"],
            sig["hidden"],
            sig["iterations"],
            float(cell),
            sig.get("scalars", CROP_SCALARS),
            sig.get("position_features", 0),
        )


def _vin_layout(scalars: int, position_features: int) -> dict:
    """The vin signature's keys for an observation other than the plain crop's (written only then, so
    a crop network's signature is what it was before measurements and positions existed)."""
    out = {"scalars": int(scalars)} if int(scalars) != CROP_SCALARS else {}
    return {**out, **({"position_features": int(position_features)} if position_features else {})}


class WorldCost(nn.Module):
    """The world's own cost of entering a point, 1 + w_r psi (a :class:`CostMap` that is not learned)."""

    def __init__(self, w_r: float):
        super().__init__()
        self.w_r = float(w_r)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return 1.0 + self.w_r * image[:, 0]


def crop_planner(env_cfg, iterations: int = 0) -> ValueIterationQNetwork:
    """The planner that sees what the crop shows: :class:`ValueIterationQNetwork` with the world's
    costs (1 + w_r psi per point entered) and, for the unseen rest of the route, the mean cost of
    the points in view per move still to go. Nothing is learned: it is the reference of what a
    policy of this observation can reach (a receding-horizon planner; ``iterations`` 0: 4 x the
    crop's side, enough to converge). Its greedy action is the argmax of its output."""
    dim, side = obs_dim_of(env_cfg), env_cfg.crop_cells
    cfg = AgentConfig(network="vin", channels=[1], hidden=[1], plan_iterations=iterations or 4 * side)
    net = ValueIterationQNetwork.from_signature(
        ValueIterationQNetwork.signature_for(cfg, dim, side, len(MOVES), env_cfg)
    )
    net.trunk["cost"] = WorldCost(env_cfg.reward.w_r)
    with torch.no_grad():
        net.trunk["remainder"].bias.fill_(-30.0)  # per move: 1 x the mean cost in view (+ 1e-13)
    return net.requires_grad_(False).eval()


def signature_for(network: str, agent_cfg, obs_dim: int, patch_size: int, n_actions: int, env=None) -> dict:
    """The signature of the network ``network`` (an ``agent.network`` name) that ``agent_cfg`` builds
    for this observation. ``env`` (the world's config) goes to the classes whose ``signature_for``
    takes it (``vin``: the crop's spacing); one written for the four arguments alone still works."""
    cls = NETWORKS.get(network)
    if "env" in inspect.signature(cls.signature_for).parameters:
        return cls.signature_for(agent_cfg, obs_dim, patch_size, n_actions, env=env)
    return cls.signature_for(agent_cfg, obs_dim, patch_size, n_actions)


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


_LAYOUTS: dict = {}  # (network class, signature as JSON) -> (canonical signature, state_dict layout)


def network_layout(sig: dict) -> tuple[dict, dict[str, tuple[int, ...]]]:
    """The canonical signature and the state_dict layout (name -> shape) of the network ``sig``
    describes; :class:`SignatureError` if it describes none. Built once per signature on the meta
    device (no memory, no initialisation) and remembered, so a library that checks every upload and
    re-reads its index does not build networks again and again."""
    cls = NETWORKS.get(signature_kind(sig))
    try:
        key = (cls, json.dumps(sig, sort_keys=True))
    except (TypeError, ValueError):  # not JSON: checked, not remembered
        key = None
    found = _LAYOUTS.get(key)
    if found is None:
        with torch.device("meta"):
            net = cls.from_signature(sig)
        found = (net.signature(), {k: tuple(v.shape) for k, v in net.state_dict().items()})
        if key is not None and len(_LAYOUTS) < 1024:
            _LAYOUTS[key] = found
    return copy.deepcopy(found[0]), dict(found[1])


def canonical_signature(sig: dict) -> dict:
    """The signature as its network writes it (e.g. ``kind: mlp`` dropped, numbers as ints)."""
    return network_layout(sig)[0]


def describe_signature(sig) -> str:
    """One line for messages: ``mlp 33 -> [128, 128] -> 4``, ``cnn 33 (5x5 patch, [16, 32]) -> [128] -> 4``
    or ``cnn 1928 (31x31 crop of 2 channels, channels [16, 32]) -> [128] -> 4``."""
    if not isinstance(sig, dict) or not sig:
        return "of unknown shape"
    kind = sig.get("kind", "mlp")
    k = sig.get("patch_size")
    if kind == "twin_correction":
        return f"twin_correction over {sig.get('n_features')} cell features"
    if kind == "vin":
        return (
            f"vin {sig.get('obs_dim')} ({k}x{k} crop, cost channels {sig.get('channels')}, "
            f"{sig.get('iterations')} iterations) -> {sig.get('n_actions')}"
        )
    image = f"crop of {sig['in_channels']} channels" if "in_channels" in sig else "patch"
    extra = f" ({k}x{k} {image}, channels {sig.get('channels')})"
    return (
        f"{kind} {sig.get('obs_dim')}{extra if kind == 'cnn' else ''} -> {sig.get('hidden')} -> {sig.get('n_actions')}"
    )
