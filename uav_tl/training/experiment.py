"""`Experiment`: one training run, from setup to results, with checkpoints and callbacks.

Read top to bottom, one run is:
  city -> radio map -> batched world (+ a fixed evaluation set scored by the planner)
  -> agent (uav_tl.agent.make_agent) -> collector -> [collect, store, update, evaluate, checkpoint]* -> results.json

A run over several cities (``cities=[york,ottawa,...]``) is the same loop: one batched world over
all their maps (:class:`~uav_tl.env.MultiCityWorld`), each city evaluated on its own pairs, and
convergence when the criterion holds in every city (:class:`~uav_tl.training.evaluation.CitiesEvaluator`).
"""

from __future__ import annotations

import json
import random
import time
from dataclasses import asdict
from pathlib import Path
from typing import Iterable, Optional

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from tqdm.auto import tqdm

from uav_tl.agent import Diverged, NetworkMismatch, network_signature_for
from uav_tl.atomic import STORAGE_ERRNOS, StorageError, write_text
from uav_tl.lock import FolderLock
from uav_tl.radio import CityMap, city_map_for, city_maps_for
from uav_tl.radio.twin import twin_report
from uav_tl.ranges import check_ranges
from uav_tl.training.callbacks import Callback
from uav_tl.training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from uav_tl.training.config import (  # noqa: F401  (defined there, re-exported)
    MEMORY_SHARE,
    RunConfig,
    TrainConfig,
    memory_estimate_bytes,
)
from uav_tl.training.device import check_device
from uav_tl.training.factory import TrainingLoop, make_run
from uav_tl.training.logging import MultiLogger

RESULTS_FILE = "results.json"
CHECKPOINT_FILE = "checkpoint.pt"
CONFIG_FILE = "config.json"


class Experiment:
    def __init__(
        self,
        cfg: RunConfig,
        run_dir: str | Path,
        callbacks: Iterable[Callback] = (),
        init_weights: Optional[dict] = None,
        init_label: str = "the given weights",
        city_map: CityMap | dict[str, CityMap] | None = None,
        run_name: Optional[str] = None,
    ):
        """``init_weights``: a Q-network state dict to start from instead of random weights
        (``init_label`` names it in errors); ``city_map``: the city's map if the caller has built it
        already (else built from ``cfg.city``; for a run over ``cfg.cities``, ``{name: CityMap}``);
        ``run_name``: the loggers' name for the run.
        How a transferred model is fine-tuned is a callback's business
        (:class:`uav_tl.transfer.FineTune`), through :attr:`eps_init` and :attr:`learning_paused`."""
        self.cfg, self.run_dir = cfg, Path(run_dir)
        self._given_city_map = city_map
        self.init_weights, self.init_label = init_weights, init_label
        self.run_name = run_name or f"{cfg.run_city}-s{cfg.seed}"
        # exploration: epsilon = max(eps_min, eps_init * decay ** episodes); None: agent.eps_init
        self.eps_init: Optional[float] = None
        # set by a callback's on_collected to store a batch without gradient steps
        self.learning_paused = False
        self.callbacks = list(callbacks)
        self.checkpoint_path = self.run_dir / CHECKPOINT_FILE
        self.lock = FolderLock(self.run_dir, hint="choose another hydra.run.dir")
        self.counters = {"frames": 0, "episodes": 0, "updates": 0, "evaluations": 0, "wall_s": 0.0}
        self.curve: list[dict] = []
        self.convergence = {
            "streak": 0,
            "streak_start": None,
            "t_adapt_episodes": None,
            "t_adapt_frames": None,
            "t_adapt_wall_s": None,
            "confirmed_at_episodes": None,
        }
        self._stop = False
        # set when learning diverged (Diverged: a loss or td-errors not finite): the run stops and says so
        self.diverged: Optional[dict] = None
        self._saved_at_episodes: Optional[int] = None  # of the last checkpoint written or resumed from
        self.setup()

    # setup ------------------------------------------------------------------------------
    def setup(self) -> None:
        check_ranges(self.cfg)
        check_device(self.cfg.device)
        self.lock.acquire()  # one writer per run folder, for the run's life
        try:
            self._setup()
        except BaseException:
            self.close()
            raise

    def _setup(self) -> None:
        cfg = self.cfg
        if self.checkpoint_path.exists() and not cfg.resume:
            raise CheckpointError(
                f"run folder {self.run_dir} already holds a checkpoint; pass resume=true to continue it "
                "or choose another hydra.run.dir"
            )
        saved = self._read_checkpoint() if cfg.resume and self.checkpoint_path.exists() else None
        torch.set_num_threads(cfg.num_threads)
        self._seed_everything(cfg.seed)
        given = self._given_city_map
        if cfg.cities:
            self.city_maps = given if isinstance(given, dict) else city_maps_for(cfg.cities, cfg.radio, cfg.env.prior)
            self.city_map = None  # several: city_maps
        else:
            self.city_map = given or city_map_for(cfg.city, cfg.radio, cfg.env.prior)
            self.city_maps = {cfg.city.name: self.city_map}
        self.radio_map = next(iter(self.city_maps.values())).radio_map  # the (first) city's
        for name, cm in self.city_maps.items():
            p = cm.radio_map.provenance
            if p.channel_model != "sionna-rt":
                print(f"[uav-tl] city {name!r}: radio map from {p.channel_model!r}, not ray-traced {p.notes}".rstrip())
        parts = make_run(
            self.city_map or self.city_maps,
            cfg.env,
            cfg.agent,
            cfg.eval,
            num_envs=cfg.train.num_envs,
            frames_per_env=cfg.train.frames_per_env,
            seed=cfg.seed,
            device=cfg.device,
        )
        self.env, self.agent, self.evaluator, self.collector = parts.env, parts.agent, parts.evaluator, parts.collector
        if self.init_weights is not None:
            self.agent.load_network(self.init_weights, source=self.init_label)
        if saved is not None:  # after the collector, whose first reset would move the world on
            self._restore(saved)
        config = asdict(cfg)  # written once the checkpoint is restored: a refused one changes nothing
        write_text(self.run_dir / CONFIG_FILE, json.dumps(config, indent=2))
        self.logger = MultiLogger(cfg.logger, self.run_dir, exp_name=self.run_name, config=config)
        for cb in self.callbacks:
            cb.on_setup(self)

    @staticmethod
    def _seed_everything(seed: int) -> None:
        random.seed(seed)
        np.random.seed(seed)
        torch.manual_seed(seed)

    def request_stop(self) -> None:
        self._stop = True

    # training ---------------------------------------------------------------------------
    def run(self) -> dict:
        """Train until the budget, the wall-clock limit or convergence; write results.json."""
        try:
            return self._run()
        except OSError as err:  # e.g. a log file on a full disk: one line, and what survives
            if err.errno not in STORAGE_ERRNOS:
                raise
            raise StorageError(
                f"cannot write {err.filename or 'a run file'} ({err.strerror}). {self._resume_hint()}"
            ) from None
        finally:
            self.close()

    def _run(self) -> dict:
        cfg, c = self.cfg, self.counters
        bar = tqdm(
            total=cfg.train.max_episodes,
            initial=min(c["episodes"], cfg.train.max_episodes),
            unit="ep",
            disable=not cfg.train.progress or cfg.train.progress_every_s > 0,
            dynamic_ncols=True,
        )
        if c["frames"] == 0:  # a resumed run keeps the epsilon it was checkpointed with
            self.agent.set_epsilon_for(c["episodes"], self.eps_init)
        for cb in self.callbacks:
            cb.on_run_start(self)
        start, last_ckpt = time.perf_counter() - c["wall_s"], time.perf_counter()
        last_line = time.perf_counter()
        next_eval = (c["episodes"] // cfg.eval.every_episodes + 1) * cfg.eval.every_episodes
        last_success = float("nan")
        loop = TrainingLoop(self.agent, self.collector, cfg.train.frames_per_update, counters=c)
        try:
            while not self._finished():  # a finished run resumed: results only
                batch = loop.collect()  # counts its frames and finished episodes
                done = batch["next", "done"].squeeze(-1)
                episode_stats = {}
                if done.any():
                    nxt = batch["next"]
                    episode_stats = {
                        f"train/{k}": float(nxt[k][done].float().mean())
                        for k in ("success", "episode_steps", "outage_count", "cost")
                    }
                    last_success = episode_stats["train/success"]
                self.agent.set_epsilon_for(c["episodes"], self.eps_init)
                self.learning_paused = False
                for cb in self.callbacks:  # e.g. fine-tuning: another epsilon, no updates yet, frozen layers
                    cb.on_collected(self, batch)
                eps = self.agent.epsilon
                try:
                    losses = loop.learn(batch, updates=not self.learning_paused)
                except Diverged as err:
                    losses = self._diverged(err)
                    c["updates"] += len(losses)  # the steps before it (the loop counts those that return)
                c["wall_s"] = time.perf_counter() - start
                scalars = {"epsilon": eps, "frames": c["frames"], **episode_stats}
                if losses:
                    scalars["loss"] = float(np.mean(losses))
                self.logger.log(scalars, step=c["episodes"])
                bar.update(min(c["episodes"], cfg.train.max_episodes) - bar.n)
                bar.set_postfix(success=f"{last_success:.2f}", eps=f"{eps:.3f}", refresh=False)
                if cfg.train.progress and 0 < cfg.train.progress_every_s <= time.perf_counter() - last_line:
                    self._progress_line(last_success, eps)
                    last_line = time.perf_counter()
                for cb in self.callbacks:
                    cb.on_batch(self, batch)

                if c["episodes"] >= next_eval:
                    self.evaluate()
                    next_eval = (c["episodes"] // cfg.eval.every_episodes + 1) * cfg.eval.every_episodes
                if time.perf_counter() - last_ckpt >= cfg.train.checkpoint_every_s:
                    self._save_or_stop()
                    last_ckpt = time.perf_counter()
        finally:
            bar.close()
        if self.diverged is not None and (not self.curve or self.curve[-1]["episodes"] != c["episodes"]):
            self.evaluate()  # what the diverged policy does, as the results' last point
        results = self.results()
        for cb in self.callbacks:  # they may add to the results
            cb.on_end(self, results)
        # the results first: on a full disk they are what matters, and the checkpoint after them
        # still lets resume=true write them again once there is space
        written = self._write_results(results)
        self._save_or_stop()
        # then what is kept outside the run folder (the library): a failure there loses neither
        for cb in self.callbacks:
            cb.on_saved(self, results)
        if json.dumps(results, indent=2) != written:  # e.g. the library entry made
            self._write_results(results)
        if results["t_adapt_episodes"] is not None:
            self.logger.log({"t_adapt_episodes": results["t_adapt_episodes"]}, step=c["episodes"])
        self.logger.close()
        return results

    def _diverged(self, err: Diverged) -> list:
        """Learning diverged: no more updates; the run evaluates what it has, writes its results
        (``results["diverged"]``) and its checkpoint, and finishes, saying so here."""
        c, losses = self.counters, list(err.losses)
        updates = c["updates"] + len(losses)  # the steps before it count (the caller adds them)
        self.diverged = {"episodes": c["episodes"], "frames": c["frames"], "updates": updates, "reason": str(err)}
        print(
            f"[uav-tl] WARNING: training diverged at episode {c['episodes']} (update {updates}): {err}; the run "
            "stops here and its results say so (try a smaller agent.lr)",
            flush=True,
        )
        return losses

    def _write_results(self, results: dict) -> str:
        text = json.dumps(results, indent=2)
        try:
            write_text(self.run_dir / RESULTS_FILE, text)
        except StorageError as err:
            raise StorageError(
                f"{err}; T_adapt = {results['t_adapt_episodes']} episodes. {self._resume_hint()}"
            ) from None
        return text

    def _progress_line(self, success: float, eps: float) -> None:
        """One line of progress (``train.progress_every_s``): episodes, training success, the last
        greedy evaluation, elapsed time."""
        c, last = self.counters, (self.curve[-1] if self.curve else None)
        evaluated = (
            f"; eval at {last['episodes']}: success {last['success_rate']:.2f}, G {last['gain_share']:+.2f}"
            if last
            else ""
        )
        if last and "cities" in last:
            evaluated += f", {last['cities_passing']}/{len(last['cities'])} cities passing"
        print(
            f"[{self.cfg.run_city} seed {self.cfg.seed}] {c['episodes']}/{self.cfg.train.max_episodes} episodes, "
            f"train success {success:.2f}, eps {eps:.3f}{evaluated}, {c['wall_s']:.0f} s",
            flush=True,
        )

    def _save_or_stop(self) -> None:
        try:
            self.save()
        except StorageError as err:
            raise StorageError(f"{err}. {self._resume_hint()}") from None

    def _resume_hint(self) -> str:
        saved = self._saved_at_episodes
        if saved is None:
            return "No checkpoint was written: free space and start again"
        return (
            f"The last good checkpoint {self.checkpoint_path} (episode {saved}) is intact: free space and rerun "
            "with resume=true"
        )

    def _finished(self) -> bool:
        t, c = self.cfg.train, self.counters
        return (
            self._stop
            or self.diverged is not None
            or c["episodes"] >= t.max_episodes
            or (t.max_wall_s > 0 and c["wall_s"] >= t.max_wall_s)
            or (t.stop_on_convergence and self.convergence["t_adapt_episodes"] is not None)
        )

    # evaluation -------------------------------------------------------------------------
    def evaluate(self) -> dict:
        c, conv = self.counters, self.convergence
        metrics = self.evaluator.evaluate(self.agent.greedy_actor)
        c["evaluations"] += 1
        passed = self.evaluator.meets_criterion(metrics)
        point = {
            "episodes": c["episodes"],
            "frames": c["frames"],
            "wall_s": round(c["wall_s"], 3),
            "updates": c["updates"],
            "passed": passed,
            **metrics,
        }
        self.curve.append(point)
        if passed:
            if conv["streak"] == 0:
                conv["streak_start"] = point
            conv["streak"] += 1
            span = c["episodes"] - conv["streak_start"]["episodes"]
            if conv["t_adapt_episodes"] is None and span >= self.cfg.eval.window_episodes:
                s = conv["streak_start"]
                conv.update(
                    t_adapt_episodes=s["episodes"],
                    t_adapt_frames=s["frames"],
                    t_adapt_wall_s=s["wall_s"],
                    confirmed_at_episodes=c["episodes"],
                )
        else:
            conv["streak"], conv["streak_start"] = 0, None
        scalars = {f"eval/{k}": v for k, v in metrics.items() if k != "cities"}
        for city, m in metrics.get("cities", {}).items():  # a run over several cities: each one's too
            scalars.update({f"eval/{city}/{k}": v for k, v in m.items()})
        self.logger.log(scalars, step=c["episodes"])
        for cb in self.callbacks:
            cb.on_evaluation(self, metrics)
        return metrics

    def results(self) -> dict:
        cfg = self.cfg
        out = {
            "city": cfg.run_city,
            "seed": cfg.seed,
            "converged": self.convergence["t_adapt_episodes"] is not None,
            "t_adapt_episodes": self.convergence["t_adapt_episodes"],
            "t_adapt_frames": self.convergence["t_adapt_frames"],
            "t_adapt_wall_s": self.convergence["t_adapt_wall_s"],
            "t_adapt_confirmed_episodes": self.convergence["confirmed_at_episodes"],  # the window's last evaluation
            "criterion": {
                "success_rate": cfg.eval.success_threshold,
                "gain_share": cfg.eval.gain_threshold,
                "window_episodes": cfg.eval.window_episodes,
                "every_episodes": cfg.eval.every_episodes,
                "eval_pairs": cfg.eval.n_pairs,
                **({"in_every_city": True} if cfg.cities else {}),
            },
            "counters": dict(self.counters),
            # None, or where learning diverged and why (the run stopped there: Diverged)
            "diverged": self.diverged,
            "final": self.curve[-1] if self.curve else None,
            "curve": self.curve,
            "optimal_cost_mean": float(self.evaluator.optimal_cost.mean()),
            "blind_cost_mean": float(self.evaluator.blind_cost.mean()),
            "map_gap": self.evaluator.map_gap,
        }
        per_city = {name: self._city_results(name, cm) for name, cm in self.city_maps.items()}
        if cfg.cities:  # each city's own radio map, summary, features, map gap and areas
            out["cities"] = per_city
        else:
            out.update(per_city[cfg.city.name])
        return out

    def _city_results(self, name: str, cm: CityMap) -> dict:
        city = cm.city
        ev = self.evaluator.evaluators[name] if self.cfg.cities else self.evaluator
        return {
            "radio_map": asdict(cm.radio_map.provenance),
            "radio_summary": cm.radio_map.extra.get("summary"),  # channel, tracing time, rays, no-ray, outage share
            "city_features": city.features().as_dict() if city else None,
            # what an imported city's import did (buildings used / skipped, height sources, clipped area)
            "city_import": city.meta if city and city.source == "osm" else None,
            "map_gap": ev.map_gap,
            "areas": {"launch": asdict(cm.launch_area), "target": asdict(cm.target_area)},
            # the map the policy was shown: the truth (None), or a prior of it and how far it is from the truth
            "prior": None
            if cm.prior is None
            else {
                "name": cm.prior.extra.get("prior"),
                "channel_model": cm.prior.provenance.channel_model,
                **twin_report(cm.radio_map, cm.prior),
            },
        }

    # checkpoints ------------------------------------------------------------------------
    def save(self) -> Path:
        """Checkpoint everything the rest of the run depends on, at a batch boundary: the agent
        (replay buffer, open n-step windows and the current sample included), the world (each
        UAV mid-flight, the hotspots, its generator), the collector's carried-over step, every
        random generator, the counters, the curve. Resuming from it continues the run exactly
        (on CPU with the same thread count: docs/usage.md, "Resuming a run")."""
        state = {
            "agent": self.agent.state_dict(),
            "counters": dict(self.counters),
            "curve": self.curve,
            "convergence": self.convergence,
            "diverged": self.diverged,
            # plain tensors, numbers and strings only: the checkpoint loads without unpickling code
            "rng": {
                "torch": torch.get_rng_state(),
                "numpy": _numpy_state_out(np.random.get_state()),
                "python": random.getstate(),
            },
            "world": self.env.world_state(),
            # the collector's next input (the observation after the last step, resets applied);
            # torchrl keeps it in a private attribute and rebuilds it with a reset on construction
            "carrier": _carrier_state(self.collector),
            "config": asdict(self.cfg),
        }
        path = save_checkpoint(state, self.checkpoint_path)
        self._saved_at_episodes = self.counters["episodes"]
        for cb in self.callbacks:
            cb.on_checkpoint(self, path)
        return path

    def _read_checkpoint(self) -> dict:
        """The checkpoint to resume from, checked before anything is built."""
        cfg = self.cfg
        network = network_signature_for(cfg.agent, cfg.env)  # what the agent will build
        state = load_checkpoint(self.checkpoint_path, expect_network=network)
        changed = config_changes(state["config"], asdict(self.cfg), asdict(type(self.cfg)()))
        if changed:
            raise CheckpointError(
                f"checkpoint {self.checkpoint_path} was made with another config "
                f"({'; '.join(changed)}); resume with the same settings or start a new run folder"
            )
        return state

    def _restore(self, state: dict) -> None:
        """The checkpoint's state into the run built for it (its layout was checked when read;
        a part inside it that does not fit, the agent's or the world's, is one line)."""
        try:
            self._restore_parts(state)
        except NetworkMismatch as err:
            raise CheckpointError(f"checkpoint {self.checkpoint_path} cannot be restored: {err}") from None
        except KeyError as err:
            raise CheckpointError(
                f"checkpoint {self.checkpoint_path} cannot be restored: {err.args[0]!r} is missing"
            ) from None
        except (TypeError, ValueError, IndexError) as err:
            first = str(err).splitlines()[0][:200] if str(err) else ""
            raise CheckpointError(
                f"checkpoint {self.checkpoint_path} cannot be restored ({type(err).__name__}: {first})"
            ) from None

    def _restore_parts(self, state: dict) -> None:
        self.agent.load_state_dict(state["agent"])
        self.counters.update(state["counters"])
        self.curve = list(state["curve"])
        self.convergence.update(state["convergence"])
        self.diverged = state.get("diverged")  # a diverged run resumed: its results only
        self._saved_at_episodes = self.counters["episodes"]
        rng = state["rng"]
        torch.set_rng_state(rng["torch"])
        np.random.set_state(_numpy_state_in(rng["numpy"]))
        random.setstate(rng["python"])
        self.env.load_world_state(state["world"])
        carrier = state["carrier"]
        if carrier is not None:
            self.collector._carrier = TensorDict(
                carrier["data"], batch_size=carrier["batch_size"], device=self.cfg.device
            )

    def close(self) -> None:
        """Stop the collector and free the run folder for another run."""
        collector, self.collector = getattr(self, "collector", None), None
        if collector is not None:
            collector.shutdown()
        self.lock.release()


def _carrier_state(collector: Optional[Collector]) -> Optional[dict]:
    carrier = getattr(collector, "_carrier", None)
    return None if carrier is None else {"batch_size": list(carrier.batch_size), "data": carrier.to_dict()}


def _numpy_state_out(state: tuple) -> list:
    """numpy's legacy RNG state with its key array as a tensor (no numpy objects in a checkpoint)."""
    name, keys, *rest = state
    return [name, torch.from_numpy(keys.astype(np.int64)), *rest]


def _numpy_state_in(state: list) -> tuple:
    name, keys, *rest = state
    return (name, keys.numpy().astype(np.uint32), *rest)


# settings a resumed run may change: budgets and bookkeeping, not the experiment itself
RESUMABLE_CHANGES = {
    "resume",
    "train.max_episodes",
    "train.max_wall_s",
    "train.stop_on_convergence",
    "train.checkpoint_every_s",
    "train.progress",
    "train.progress_every_s",
    "agent.compile_loss",  # the same maths, compiled or not
    "logger",
}


def config_changes(old: dict, new: dict, defaults: dict | None = None, prefix: str = "") -> list[str]:
    """The settings that differ between a checkpoint's config and this run's. A setting the
    checkpoint predates (absent from ``old``) counts as unchanged while this run keeps its default."""
    out, defaults = [], defaults or {}
    for key in sorted(set(old) | set(new)):
        path = f"{prefix}{key}"
        if path in RESUMABLE_CHANGES:
            continue
        a, b = old.get(key), new.get(key)
        if key not in old and key in defaults and b == defaults[key]:
            continue
        if isinstance(a, dict) and isinstance(b, dict):
            d = defaults.get(key)
            out += config_changes(a, b, d if isinstance(d, dict) else {}, path + ".")
        elif a != b:
            out.append(f"{path}: {a!r} -> {b!r}")
    return out
