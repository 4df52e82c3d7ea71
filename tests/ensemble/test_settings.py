"""`BcRnnEnsemble` takes its settings from `BcRnnEnsembleSettings`, the one source of their
defaults; the keyword form validates into it."""

from __future__ import annotations

import inspect
from pathlib import Path

import pytest

pytest.importorskip("torch")

from safechem_core.ensemble.config import (
    BcRnnEnsembleConfig,
    BcRnnEnsembleSettings,
)
from safechem_core.ensemble.estimator import BcRnnEnsemble
from safechem_core.errors import ConfigError
from tests.ensemble.ensemble_helpers import random_checkpoint


def test_no_settings_are_the_models_defaults() -> None:
    ckpt, _ = random_checkpoint(n_members=3, hidden=8, layers=1, modes=2)
    est = BcRnnEnsemble(ckpt, "h")
    defaults = BcRnnEnsembleSettings()
    assert est.settings == defaults
    assert est.n_members == 3  # n_members None: all
    assert est.precision == defaults.precision and est.action_mode == defaults.action_mode
    assert est.chunk_decay == defaults.chunk_decay
    assert est.hidden_reset == ckpt.config.seq_length  # 'seq_length'
    assert est.identity == BcRnnEnsemble(ckpt, "h", BcRnnEnsembleSettings()).identity


def test_constructor_and_load_repeat_no_setting() -> None:
    for fn in (BcRnnEnsemble.__init__, BcRnnEnsemble.load):
        params = inspect.signature(fn).parameters.values()
        with_defaults = {p.name for p in params if p.default is not inspect.Parameter.empty}
        assert with_defaults == {"settings"}, fn
    settings = set(BcRnnEnsembleSettings.model_fields)
    assert set(BcRnnEnsembleConfig.model_fields) == settings | {"checkpoint"}


def test_keywords_validate_into_the_model() -> None:
    ckpt, _ = random_checkpoint(n_members=3, hidden=8, layers=1, modes=2)
    est = BcRnnEnsemble(ckpt, "h", members=2, device="cpu", precision="bfloat16")
    assert est.n_members == 2 and est.settings.n_members == 2  # 'members' is n_members' alias
    assert BcRnnEnsemble(ckpt, "h", n_members=2).identity.members == 2
    with pytest.raises(ConfigError, match=r"'member'.*Fix: remove it"):
        BcRnnEnsemble(ckpt, "h", member=2)
    with pytest.raises(ConfigError, match="chunk_decay"):
        BcRnnEnsemble(ckpt, "h", chunk_decay=2.0)
    with pytest.raises(ConfigError, match="n_members=members=4 but the checkpoint holds 3"):
        BcRnnEnsemble(ckpt, "h", members=4)
    with pytest.raises(ConfigError, match="not a BcRnnEnsembleSettings"):
        BcRnnEnsemble(ckpt, "h", 2)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="got a config and the fields"):
        BcRnnEnsemble(ckpt, "h", BcRnnEnsembleSettings(), device="cpu")


def test_a_config_is_its_settings(tmp_path: Path) -> None:
    ckpt, _ = random_checkpoint(n_members=3, hidden=8, layers=1, modes=2)
    cfg = BcRnnEnsembleConfig(checkpoint=str(tmp_path / "x.pt"), members=1, device="cpu")
    assert BcRnnEnsemble(ckpt, "h", cfg).settings is cfg
    # load checks the settings before it reads the file (which does not exist here)
    with pytest.raises(ConfigError, match="'precison'"):
        BcRnnEnsemble.load(tmp_path / "x.pt", precison="int8")
