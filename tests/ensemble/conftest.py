"""Fixtures for the ensemble tests."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("torch")

from ensemble_helpers import random_checkpoint


@pytest.fixture
def checkpoint_file(tmp_path: Path) -> Path:
    """A saved random 3-member checkpoint."""
    ckpt, _ = random_checkpoint()
    path = tmp_path / "ens.pt"
    ckpt.save(path)
    return path
