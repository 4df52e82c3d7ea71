"""The guard against an under-fit ensemble: on held-out demos, a small quick-preset ensemble
must predict the demonstrator's joint targets clearly better than copying the velocity.

With joint-position targets tracked by stiff servos, ``q + g * qdot`` alone explains 97.7-99.3 %
of a label's variance; the old quick recipe lost to it on every joint (its teacher-forced error
was 1.2-2.6x the baseline's: docs/results/policy_recipe.md). Ranking by NLL never showed that.

The new quick recipe does not pass it either (1.1-3.7x in every run measured), so the test is
a strict xfail: it documents the gap, and the day a recipe closes it the XPASS fails the run
and the marker must go. Beating the baseline is not sufficient: a frame that builds
``q + g * qdot`` into the action wins here and is unstable in closed loop (the same doc). Nor
is it necessary: the `cpu` preset's lift ensemble without the velocity inputs
(``rel_rot6d_fine_novel_v1``) is 1.2-1.8x the baseline and succeeds in 100 of 100 held-out
episodes in both engines (docs/results/cpu_recipe_novel/).

Not reachable at a test's budget (measured 2026-12-18 with the quick recipe, 2 members and
the cpu preset's fine features): a mean ratio of 2.87 after 600 steps and 2.04 after 1,500 on
32 lift demos, 1.16 after 6,000 (139 s of training) and 1.07 after 12,000 (254 s) on 128; the
bar is 0.8. The full cpu recipe (28,000 steps of batch 32, 900 demos) passes it with the
velocity readings (0.48-0.66) and with their finite difference, the preset now (0.47-0.68).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("casadi")

import safechem_core as sc  # noqa: E402
from safechem_core.datasets.robomimic import read_robomimic  # noqa: E402
from safechem_core.demos import collect_demos  # noqa: E402
from safechem_core.ensemble import BcRnnEnsemble, train_config, train_ensemble  # noqa: E402
from safechem_core.ensemble.diagnostics import teacher_forced_error  # noqa: E402

needs_mujoco = pytest.mark.skipif(
    "mujoco" not in sc.available("simulator"), reason="mujoco simulator not registered"
)


@pytest.mark.sim
@needs_mujoco
@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,  # any other error is a real failure
    reason="the quick recipe's teacher-forced error is still above copy-the-velocity "
    "(docs/results/policy_recipe.md)",
)
def test_quick_ensemble_beats_copying_the_velocity_on_held_out_demos(tmp_path: Path) -> None:
    demos = tmp_path / "lift.hdf5"
    collect_demos("mujoco", "lift", 32, demos, n_envs=16, seed=3, valid_fraction=0.2)
    # the quick preset as the demo trains it, smaller: 2 members, a fifth of its steps
    cfg = train_config("quick", n_members=2, epochs=12, subset_fraction=1.0)
    res = train_ensemble(demos, cfg, tmp_path / "lift.pt")
    ds = read_robomimic(demos, with_hash=False)
    est = BcRnnEnsemble.load(res.checkpoint, device="cpu", hidden_reset="never")
    err = teacher_forced_error(est, ds.split("valid"), ds.split("train"))
    report = err.as_dict()
    assert err.n_demos >= 5, report
    # clearly below: a fifth lower on average, and worse on no joint
    assert float(np.mean(err.ratio)) < 0.8, report
    assert np.all(err.ratio < 1.0), report
