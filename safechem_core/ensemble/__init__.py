"""The BC-RNN ensemble estimator (``bc-rnn-ensemble``): training, checkpoints, batched inference.

Importing this package does not import torch: the config models come from the torch-free
`safechem_core.ensemble.config`, and `BcRnnEnsemble`, `train_ensemble`, `load_checkpoint` are
resolved on first attribute access.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from .config import PRESETS, BcRnnEnsembleConfig, BcRnnTrainConfig, train_config

if TYPE_CHECKING:
    from .checkpoint import EnsembleCheckpoint, load_checkpoint
    from .estimator import BcRnnEnsemble
    from .train import TrainResult, train_ensemble

_LAZY = {
    "BcRnnEnsemble": "safechem_core.ensemble.estimator",
    "EnsembleCheckpoint": "safechem_core.ensemble.checkpoint",
    "load_checkpoint": "safechem_core.ensemble.checkpoint",
    "TrainResult": "safechem_core.ensemble.train",
    "train_ensemble": "safechem_core.ensemble.train",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'safechem_core.ensemble' has no attribute {name!r}")
    from ..errors import require

    require("torch", "torch")
    return getattr(importlib.import_module(module), name)


__all__ = [
    "PRESETS",
    "BcRnnEnsemble",
    "BcRnnEnsembleConfig",
    "BcRnnTrainConfig",
    "EnsembleCheckpoint",
    "TrainResult",
    "load_checkpoint",
    "train_config",
    "train_ensemble",
]
