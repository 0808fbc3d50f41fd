"""Fine-tuning a transferred model: a callback on the training run (:class:`FineTune`).

A run that starts from another city's model (the run's ``init_weights``) is fine-tuned as
:class:`~uav_tl.transfer.config.FineTuneConfig` says: epsilon from ``eps_init`` (the paper's 0.5)
instead of 1; a zero-shot evaluation before any update (episode 0 of the curve); for the first
``prefill_frames`` frames the transferred policy flies almost greedily and its rollouts fill the
replay buffer without gradient steps; optionally frozen shared layers and a smaller learning rate
for the first episodes. At the end it adds the fine-tuning dip (zero-shot success and the lowest
success after it) to the results. Every decision depends on the run's counters only, so a resumed
run fine-tunes exactly as an uninterrupted one.
"""

from __future__ import annotations

from typing import Optional

from uav_tl.training import Callback, Experiment
from uav_tl.transfer.config import FineTuneConfig


class FineTune(Callback):
    def __init__(self, cfg: FineTuneConfig):
        self.cfg = cfg

    @staticmethod
    def transferred(exp: Experiment) -> bool:
        return exp.init_weights is not None

    def on_setup(self, exp: Experiment) -> None:
        if self.transferred(exp):
            exp.eps_init = self.cfg.eps_init

    def on_run_start(self, exp: Experiment) -> None:
        if self.transferred(exp) and self.cfg.zero_shot_eval and exp.counters["evaluations"] == 0:
            exp.evaluate()  # the source's zero-shot performance, at episode 0 of the curve

    def on_collected(self, exp: Experiment, batch) -> None:
        if not self.transferred(exp):
            return
        ft, c = self.cfg, exp.counters
        if c["frames"] <= ft.prefill_frames:
            exp.agent.set_epsilon(ft.prefill_epsilon)
            exp.learning_paused = True
        exp.agent.set_trunk_frozen(c["episodes"] < ft.freeze_episodes)
        exp.agent.set_lr_scale(ft.lr_scale if c["episodes"] < ft.lr_scale_episodes else 1.0)

    def on_end(self, exp: Experiment, results: dict) -> None:
        results["finetune_dip"] = finetune_dip(exp.curve) if self.transferred(exp) else None


def finetune_dip(curve: list[dict]) -> Optional[dict]:
    """For a transferred run's curve: zero-shot success and the lowest success seen after it."""
    if not curve or curve[0]["episodes"] != 0:
        return None
    zero, later = curve[0], curve[1:]
    if not later:
        return {
            "zero_shot_success": zero["success_rate"],
            "zero_shot_gain_share": zero.get("gain_share"),
            "min_success": None,
            "dip": None,
        }
    low = min(later, key=lambda p: p["success_rate"])
    return {
        "zero_shot_success": zero["success_rate"],
        "zero_shot_gain_share": zero.get("gain_share"),
        "zero_shot_regret": zero["regret_ratio"],
        "min_success": low["success_rate"],
        "min_success_at_episodes": low["episodes"],
        "dip": zero["success_rate"] - low["success_rate"],
    }
