"""Map-blind policies and the optimal policy, as actors the evaluation flies like a learned one.

Each policy reads ``position`` and ``target`` from the tensordict (and nothing of the radio map)
and writes ``action`` (0 north, 1 south, 2 east, 3 west, as in :mod:`uav_tl.env.dynamics`):

* ``axis_greedy``: a step along the axis with the larger remaining offset (ties: east-west);
* ``x_then_y`` / ``y_then_x``: every east-west move first, then every north-south one (or the
  other way round);
* ``random_staircase``: at each step, one of the moves that shortens the remaining offset, drawn
  uniformly (seeded): a random fewest-steps path.

They are the trivial baselines a convergence criterion must reject: a task in which one of them
meets the criterion does not need the radio map. :class:`OptimalPolicy` follows the planner's
exact cost-to-go and must meet it.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from tensordict import TensorDict, TensorDictBase

from uav_tl.env import dynamics as dyn
from uav_tl.env.planner import OptimalPlanner, grid_of

BLIND_POLICIES = ("axis_greedy", "x_then_y", "y_then_x", "random_staircase")


def _axis_moves(off: torch.Tensor, half_step: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """(x move, y move, x still open, y still open) for remaining offsets ``off [N, 2]``."""
    dx, dy = off[..., 0], off[..., 1]
    ax = torch.where(dx > 0, 2, 3)
    ay = torch.where(dy > 0, 0, 1)
    return ax, ay, dx.abs() > half_step, dy.abs() > half_step


class BlindPolicy:
    """One of :data:`BLIND_POLICIES` as a tensordict actor (``policy(td) -> td`` with ``action``)."""

    def __init__(self, kind: str, step_length: float, seed: int = 0):
        if kind not in BLIND_POLICIES:
            raise ValueError(f"unknown map-blind policy {kind!r}; choose one of {', '.join(BLIND_POLICIES)}")
        self.kind, self.half = kind, float(step_length) / 2.0
        self.gen = torch.Generator().manual_seed(int(seed))

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        off = td["target"] - td["position"]
        ax, ay, open_x, open_y = _axis_moves(off, self.half)
        if self.kind == "axis_greedy":
            action = torch.where(off[..., 0].abs() >= off[..., 1].abs(), ax, ay)
        elif self.kind == "x_then_y":
            action = torch.where(open_x | ~open_y, ax, ay)
        elif self.kind == "y_then_x":
            action = torch.where(open_y | ~open_x, ay, ax)
        else:  # random staircase: uniform among the moves that shorten an open axis
            coin = torch.rand(off.shape[:-1], generator=self.gen) < 0.5
            pick_x = torch.where(open_x & open_y, coin, open_x | ~open_y)
            action = torch.where(pick_x, ax, ay)
        td.set("action", action.to(torch.int64))
        return td


class OptimalPolicy:
    """Greedy on the planner's exact cost-to-go for a fixed list of targets (one per env row).

    ``costs_to_go [P, cells]``: row i is ``planner.cost_to_go(targets[i])``, and row i of the
    tensordict flies towards that target: the move minimising the step cost (1 + w_r psi at the
    next cell) plus the cost-to-go from there; leaving the map is never chosen.
    """

    def __init__(self, planner, costs_to_go: np.ndarray):
        self.geo = planner.geo
        self.ctg = np.asarray(costs_to_go, dtype=np.float64)
        self.step_cost = 1.0 + planner.w_r * planner.map.psi.reshape(-1).astype(np.float64)
        self.moves = np.asarray(dyn.MOVES)

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        pos = td["position"].cpu().numpy().astype(np.float64)
        rows = np.arange(len(pos))
        scores = np.full((len(pos), len(self.moves)), np.inf)
        for a, mv in enumerate(self.moves):
            nxt = pos + mv * self.geo.step
            ok = dyn.inside(self.geo, nxt)
            idx = dyn.cell_index(np, self.geo, nxt)
            scores[:, a] = np.where(ok, self.step_cost[idx] + self.ctg[rows, idx], np.inf)
        td.set("action", torch.as_tensor(scores.argmin(1), dtype=torch.int64))
        return td


# planners over what a policy of the twin task is shown (env.prior: a prior of the map, not the truth) ----
# None of them learns: each plans on the prior (and on what the UAV has measured of the truth so far),
# and is flown and scored on the truth. A criterion that one of them meets does not measure learning.
PRIOR_PLANNERS = ("dijkstra_prior", "lookahead_prior", "replan_measured")


class LookaheadPolicy:
    """k-step lookahead on a map (the prior), without detours: of the sequences of ``k`` moves that
    each shorten the remaining offset (as a fewest-steps path does, so the UAV never hovers or
    turns back), the one whose cells cost least, 1 + w_r psi each, until the target is reached;
    the first move of it. Every such sequence leaves the same distance to go, so the unseen rest
    of the route does not enter. Each move of such a sequence is along x or along y, towards the
    target: 2^k sequences per UAV, batched over the rows (one target each), no loop over UAVs."""

    def __init__(self, radio_map, step_length: float, w_r: float, k: int):
        if not 1 <= k <= 12:
            raise ValueError(f"a lookahead takes 1 to 12 moves, got {k}")
        ny, nx = radio_map.shape
        self.geo = dyn.Geometry(
            radio_map.origin[0], radio_map.origin[1], radio_map.cell_size, nx, ny, float(step_length), 1.0
        )
        self.cost = 1.0 + w_r * torch.as_tensor(radio_map.psi.reshape(-1), dtype=torch.float32)
        bits = (torch.arange(2**k)[:, None] >> torch.arange(k)[None, :]) & 1  # [S, k]: 1 = a move along y
        self.along_y = bits.bool()

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        step = self.geo.step
        pos = td["position"].to(torch.float32)
        off = (td["target"].to(torch.float32) - pos) / step  # [N, 2] in steps
        sign = torch.where(off >= 0, 1.0, -1.0)  # [N, 2]: the way towards the target along each axis
        y = self.along_y[None, :, :, None]  # [1, S, k, 1]
        mv = torch.where(y, torch.tensor([0.0, 1.0]), torch.tensor([1.0, 0.0])) * sign[:, None, None, :]
        after = mv.cumsum(2)  # [N, S, k, 2]
        rem = off[:, None, None, :] - (after - mv)  # what is left before each move
        shortens = (rem * mv).sum(-1) > 0.5  # the move's axis still has half a step to go
        left = off[:, None, None, :] - after
        at_goal = (left * left).sum(-1) <= 1.0 + 1e-6
        done_before = torch.cat([torch.zeros_like(at_goal[..., :1]), at_goal[..., :-1]], -1).cummax(-1).values
        pts = pos[:, None, None, :] + after * step
        valid = ((shortens | done_before) & dyn.inside(self.geo, pts)).all(-1)  # [N, S]
        planned = (self.cost[dyn.cell_index(torch, self.geo, pts)] * ~done_before).sum(-1)
        planned = torch.where(valid, planned, torch.full_like(planned, float("inf")))
        best = planned.argmin(-1)
        first_y = self.along_y[best, 0]
        action = torch.where(first_y, torch.where(sign[:, 1] > 0, 0, 1), torch.where(sign[:, 0] > 0, 2, 3))
        td.set("action", action.to(torch.int64))
        return td


class PriorDijkstraPolicy(OptimalPolicy):
    """Dijkstra on the prior: greedy on the exact cost-to-go of the *prior* map for each row's target
    (:class:`OptimalPolicy` with a planner over the prior), flown through the truth."""

    def __init__(self, prior_map, step_length: float, w_r: float, targets: np.ndarray):
        planner = OptimalPlanner(prior_map, step_length, w_r)
        super().__init__(planner, np.stack([planner.cost_to_go(t) for t in np.asarray(targets)]))


def route_costs(policy: OptimalPolicy, truth_psi: np.ndarray, w_r: float, launches, targets, limit: int = 10_000):
    """``[P]``: the cost on the truth (1 + w_r psi of every cell entered, ``truth_psi`` flat) of the whole
    route ``policy`` (a planner's greedy policy, one target per row) flies from each launch to its
    target, with no step limit (up to ``limit`` moves: inf beyond, as for a route that loops)."""
    pos = np.asarray(launches, np.float64).copy()
    targets = np.asarray(targets, np.float64)
    cost, live = np.zeros(len(pos)), np.ones(len(pos), bool)
    moves = np.asarray(dyn.MOVES) * policy.geo.step
    for _ in range(limit):
        live &= dyn.distance(np, pos, targets) > policy.geo.step + 1e-6
        if not live.any():
            return cost
        td = TensorDict(position=torch.as_tensor(pos, dtype=torch.float32), batch_size=[len(pos)])
        step = moves[policy(td)["action"].numpy()]
        pos[live] += step[live]
        cost[live] += 1.0 + w_r * truth_psi[dyn.cell_index(np, policy.geo, pos[live])]
    cost[live] = np.inf
    return cost


class ReplanningPolicy:
    """Replanning on the prior corrected by what the UAV has measured so far: at every step the UAV
    measures the truth's psi of the cell it is in (as the twin task's sensing does); the residuals
    e_j = truth - prior at the measured cells correct the prior around them,

        psi'(x) = clip(prior(x) + sum_j K(x, x_j) e_j / (shrink + sum_j K(x, x_j)), 0, 1),

    with a Gaussian kernel K of ``length_m`` (errors of a twin are spatially correlated, so a
    measurement says something about its neighbours; ``length_m=inf``: one bias over the whole map),
    and the next move is the first of Dijkstra's route on psi' to the row's target. Dijkstra runs
    on the lattice of cells one move apart that the UAV can reach (its launch cell's lattice), and
    only when a new measurement changed psi' by more than ``tol`` somewhere; the memory of a row is
    forgotten when it flies a new episode (its step count is 0)."""

    def __init__(
        self,
        prior_map,
        truth_map,
        step_length: float,
        w_r: float,
        targets: np.ndarray,
        length_m: float = 50.0,
        shrink: float = 0.5,
        tol: float = 0.01,
    ):
        self.geo, self.centres = grid_of(prior_map, step_length)
        self.prior = prior_map.psi.reshape(-1).astype(np.float64)
        self.truth = truth_map.psi.reshape(-1).astype(np.float64)
        self.w_r, self.length, self.shrink, self.tol = float(w_r), float(length_m), float(shrink), float(tol)
        self.targets = np.asarray(targets, dtype=np.float64)
        self.s = int(round(step_length / prior_map.cell_size))
        self.moves = np.asarray(dyn.MOVES)
        self.rows: dict[int, dict] = {}
        self._lattices: dict[tuple, dict] = {}

    def _lattice(self, cell: int) -> dict:
        """The lattice (cells one move apart) that ``cell`` lies on, made once per offset: its cells,
        their centres, the reversed move graph as a CSR matrix whose ``data`` a plan overwrites (with
        ``dst``, the cell each stored edge enters), and each cell's neighbour per move (-1: off the map)."""
        nx, s = self.geo.nx, self.s
        key = (cell % nx % s, cell // nx % s)
        if key in self._lattices:
            return self._lattices[key]
        ox, oy = key
        xs, ys = np.arange(ox, nx, s), np.arange(oy, self.geo.ny, s)
        lx, ly = len(xs), len(ys)
        cells = (ys[:, None] * nx + xs[None, :]).reshape(-1)
        iy, ix = np.mgrid[0:ly, 0:lx]
        here = (iy * lx + ix).reshape(-1)
        nb = np.full((lx * ly, len(self.moves)), -1, dtype=np.int64)
        src, dst = [], []
        for a, (dx, dy) in enumerate(self.moves):
            jx, jy = ix + int(dx), iy + int(dy)
            ok = (jx >= 0) & (jx < lx) & (jy >= 0) & (jy < ly)
            nb[here[ok.reshape(-1)], a] = (jy * lx + jx)[ok]
            src.append((iy * lx + ix)[ok])
            dst.append((jy * lx + jx)[ok])
        src, dst = np.concatenate(src), np.concatenate(dst)
        n = len(cells)
        reverse = csr_matrix((np.ones(len(src)), (dst, src)), shape=(n, n))  # rows: the cell entered
        entered = np.repeat(np.arange(n), np.diff(reverse.indptr))  # the cell each stored edge enters
        lat = {"key": key, "lx": lx, "cells": cells, "centres": self.centres[cells], "nb": nb}
        lat.update(reverse=reverse, entered=entered)
        self._lattices[key] = lat
        return lat

    def _index(self, lat: dict, cell: int) -> int:
        """The lattice index of ``cell`` (which lies on ``lat``)."""
        nx, s = self.geo.nx, self.s
        return (cell // nx // s) * lat["lx"] + (cell % nx) // s

    def _new_row(self, cell: int, target: np.ndarray) -> dict:
        lat = self._lattice(cell)
        n = len(lat["cells"])
        d = np.sqrt(((lat["centres"] - target) ** 2).sum(-1))
        goals = np.flatnonzero(d <= self.geo.step + 1e-6)
        row = {"lattice": lat, "goals": goals, "measured": set(), "num": np.zeros(n), "den": np.zeros(n)}
        row.update(steps=-1, psi_lat=None)
        return row

    def _measure(self, row: dict, cell: int) -> np.ndarray:
        """Fold the measurement of ``cell`` into the row's correction; psi' on its lattice."""
        lat = row["lattice"]
        e = self.truth[cell] - self.prior[cell]
        if np.isinf(self.length):
            k = np.ones(len(lat["cells"]))
        else:
            d2 = ((lat["centres"] - self.centres[cell]) ** 2).sum(-1)
            k = np.exp(-0.5 * d2 / self.length**2)
        row["num"] += k * e
        row["den"] += k
        return np.clip(self.prior[lat["cells"]] + row["num"] / (self.shrink + row["den"]), 0.0, 1.0)

    def _plan(self, row: dict, psi: np.ndarray) -> None:
        lat = row["lattice"]
        reverse = lat["reverse"]
        reverse.data[:] = 1.0 + self.w_r * psi[lat["entered"]]
        n = len(lat["cells"])
        goals = row["goals"]
        ctg = np.full(n, np.inf) if len(goals) == 0 else dijkstra(reverse, indices=goals, min_only=True)
        row["ctg"], row["psi_lat"] = ctg, psi

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        pos = td["position"].cpu().numpy().astype(np.float64)
        steps = td["episode_steps"].reshape(-1).cpu().numpy()
        cells = dyn.cell_index(np, self.geo, pos)
        done = td.get("done", None)
        done = np.zeros(len(pos), bool) if done is None else done.reshape(-1).cpu().numpy()
        actions = np.zeros(len(pos), dtype=np.int64)
        for i in np.flatnonzero(~done):  # per UAV: each row's plan is one C-level Dijkstra on its own corrected map
            row, cell = self.rows.get(i), int(cells[i])
            if row is None or (steps[i] == 0 and row["steps"] != 0):  # a new episode
                row = self.rows[i] = self._new_row(cell, self.targets[i])
            if row["steps"] != steps[i]:  # a new step: measure the cell the UAV is in
                row["steps"] = int(steps[i])
                if cell not in row["measured"]:
                    row["measured"].add(cell)
                    psi = self._measure(row, cell)
                    if row["psi_lat"] is None or np.abs(psi - row["psi_lat"]).max() > self.tol:
                        self._plan(row, psi)
            actions[i] = self._next_move(row, self._index(row["lattice"], cell))
        td.set("action", torch.as_tensor(actions))
        return td

    def _next_move(self, row: dict, j: int) -> int:
        """The move into the neighbour of lattice point ``j`` with the least step cost plus cost-to-go."""
        nb = row["lattice"]["nb"][j]
        ok = nb >= 0
        score = np.where(ok, 1.0 + self.w_r * row["psi_lat"][nb] + row["ctg"][nb], np.inf)
        return int(score.argmin())
