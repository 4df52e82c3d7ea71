"""Presets, lazy torch import, the GMM head against torch.distributions, sequence windows."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from safechem_core.datasets import Episode  # noqa: E402
from safechem_core.ensemble.config import PRESETS, BcRnnTrainConfig, train_config  # noqa: E402
from safechem_core.ensemble.data import (  # noqa: E402
    BatchStream,
    Normaliser,
    SequenceData,
    member_rng,
    member_subset,
)
from safechem_core.ensemble.gmm import (  # noqa: E402
    best_mode_action,
    gmm_nll,
    mixture_mean_action,
    split_head,
)
from safechem_core.errors import ConfigError  # noqa: E402


def test_paper_preset_has_the_papers_numbers() -> None:
    # the SAFE-CHEM paper, "Experimental setup": 15 members, 2 x 400 LSTM, seq 16, 10 modes,
    # Adam 1e-4, batch 100, 1000 epochs, 25 % subsets
    cfg = train_config("paper")
    assert (cfg.n_members, cfg.n_layers, cfg.hidden_dim, cfg.seq_length, cfg.n_modes) == (
        15,
        2,
        400,
        16,
        10,
    )
    assert (cfg.lr, cfg.batch_size, cfg.epochs, cfg.subset_fraction) == (1e-4, 100, 1000, 0.25)


def test_presets_validate_and_every_field_overrides() -> None:
    for name in PRESETS:
        assert isinstance(train_config(name), BcRnnTrainConfig)
    cfg = train_config("cpu", hidden_dim=33, steps_per_epoch=None)
    assert cfg.hidden_dim == 33 and cfg.steps_per_epoch is None
    with pytest.raises(ConfigError, match="unknown preset"):
        train_config("huge")
    with pytest.raises(ConfigError, match="subset_fraction"):
        train_config("quick", subset_fraction=0.0)
    with pytest.raises(ConfigError, match="device"):
        train_config("quick", device="tpu")


def test_importing_the_sdk_and_listing_plugins_does_not_import_torch() -> None:
    code = (
        "import sys, safechem_core, safechem_core.ensemble, safechem_core.ensemble.config\n"
        "from safechem_core.plugins import PluginHost\n"
        "h = PluginHost(entrypoints=False)\n"
        "assert 'bc-rnn-ensemble' in h.available('estimator')\n"
        "h.config_model('estimator', 'bc-rnn-ensemble')\n"
        "assert 'torch' not in sys.modules, 'torch was imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_gmm_nll_matches_torch_distributions() -> None:
    gen = torch.Generator().manual_seed(0)
    k, a = 4, 3
    raw = torch.randn(5, 2, 2 * k * a + k, generator=gen, dtype=torch.float64)
    target = torch.randn(5, 2, a, generator=gen, dtype=torch.float64)
    means, std, logits = split_head(raw, k, a, min_std=1e-4)
    assert torch.all(std > 1e-4)
    dist = torch.distributions
    ref = dist.MixtureSameFamily(
        dist.Categorical(logits=logits), dist.Independent(dist.Normal(means, std), 1)
    )
    torch.testing.assert_close(gmm_nll(means, std, logits, target), -ref.log_prob(target))
    torch.testing.assert_close(mixture_mean_action(means, logits), ref.mean)
    best = best_mode_action(means, logits)
    idx = logits.argmax(-1)
    for i in range(5):
        for j in range(2):
            torch.testing.assert_close(best[i, j], means[i, j, idx[i, j]])


def test_windows_pad_with_the_last_step_and_mask_it() -> None:
    eps = [
        Episode("demo_0", np.arange(3 * 29.0).reshape(3, 29), np.ones((3, 8))),
        Episode("demo_1", np.arange(2 * 29.0).reshape(2, 29) + 1000, np.ones((2, 8))),
    ]
    norm = Normaliser(np.zeros(29), np.ones(29), np.zeros(8), np.ones(8))
    data = SequenceData.build(eps, norm)
    assert data.n_windows == 5
    obs, _, mask = data.gather(np.array([1, 3]), seq_length=4)
    np.testing.assert_array_equal(obs[0, :, 0], [29, 58, 58, 58])  # demo_0 from step 1
    np.testing.assert_array_equal(mask[0], [1, 1, 0, 0])
    np.testing.assert_array_equal(obs[1, :, 0], [1000, 1029, 1029, 1029])  # demo_1 from 0
    np.testing.assert_array_equal(mask[1], [1, 1, 0, 0])
    np.testing.assert_array_equal(data.windows_of(np.array([1])), [3, 4])


def test_subsets_and_batches_are_seeded() -> None:
    a = member_subset(40, 0.25, member_rng(0, 3))
    assert a.size == 10 and np.unique(a).size == 10
    np.testing.assert_array_equal(a, member_subset(40, 0.25, member_rng(0, 3)))
    assert not np.array_equal(a, member_subset(40, 0.25, member_rng(0, 4)))
    stream = BatchStream(np.arange(7), 3, np.random.default_rng(0))
    seen = np.concatenate([stream.next() for _ in range(7)])  # 21 = three full passes
    assert sorted(seen[:7]) == list(range(7)) and sorted(seen[7:14]) == list(range(7))
