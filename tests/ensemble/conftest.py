"""Fixtures for the ensemble tests."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import pytest

pytest.importorskip("torch")

from tests.ensemble.ensemble_helpers import has_loop, random_checkpoint


@pytest.fixture
def checkpoint_file(tmp_path: Path) -> Path:
    """A saved random 3-member checkpoint."""
    ckpt, _ = random_checkpoint()
    path = tmp_path / "ens.pt"
    ckpt.save(path)
    return path


@pytest.fixture
def compiled() -> Iterator[ModuleType]:
    """The compiled kernels (`safechem_core.ensemble._native`), with the CPU's best inner loop
    restored afterwards. CI builds them (SAFECHEM_REQUIRE_NATIVE=1 there makes their absence a
    failure); an install without a C compiler skips these tests, saying so."""
    from safechem_core.ensemble import native

    if native.NATIVE is None:
        if os.environ.get("SAFECHEM_REQUIRE_NATIVE"):
            pytest.fail("safechem_core.ensemble._native was not built (see setup.py)")
        pytest.skip("safechem_core.ensemble._native is not built here (no C compiler)")
    module = native.NATIVE
    best = "avx512" if has_loop(module, "avx512") else "generic"
    yield module
    module.select(best)
