import os

import numpy as np
import pytest
import torch

os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("WANDB_SILENT", "true")
torch.set_num_threads(1)

from uav_tl.radio import Provenance, RadioMap  # noqa: E402


def make_map(psi: np.ndarray, sinr_db: np.ndarray | None = None, cell: float = 5.0) -> RadioMap:
    psi = np.asarray(psi, dtype=np.float32)
    if sinr_db is None:
        sinr_db = np.where(psi > 0.5, -3.0, 10.0)
    return RadioMap(
        sinr_db=sinr_db, psi=psi, origin=(0.0, 0.0), cell_size=cell, altitude=100.0,
        stations=np.array([[0.0, 0.0, 25.0]]), provenance=Provenance("hand-made", 450e6),
    )


@pytest.fixture
def flat_map():
    """A 40 x 40 cell (200 m) map with psi = 0 everywhere."""
    return make_map(np.zeros((40, 40)))
