"""The in-tree FSM backup and the simulators still run under the envelope, untouched.

The learned side is switched off (it raises), so the FSM drives every step through the Shield;
in normal operation the envelope must not clamp a single FSM command, and the episodes must end
as they do with the FSM alone.
"""

from __future__ import annotations

import numpy as np
import pytest

import safechem_core as sc
from safechem_core.interfaces import EstimatorOutput, UncertaintyEstimator
from safechem_core.shield import Shield

pytestmark = pytest.mark.sim  # needs a physics engine: outside the `-m "not sim"` lane


class Off(UncertaintyEstimator):
    n_members = 1

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        pass

    def predict(self, obs: np.ndarray) -> EstimatorOutput:
        raise RuntimeError("learned side off: the backup drives")


def episodes(sim: str, task: str, shielded: bool, n: int = 2) -> tuple[np.ndarray, int]:
    env = sc.make_env(sim, task, n_envs=n, seed=0)
    backup = sc.create("backup", "fsm", task=task)
    obs, _ = env.reset(seed=0)
    backup.reset(n_envs=n)
    shield = Shield(Off(), sc.create("switcher", "peak-window"), backup, None) if shielded else None
    if shield is not None:
        shield.reset(n)
    done, success, touched = np.zeros(n, bool), np.zeros(n, bool), 0
    try:
        for _ in range(600):
            state = env.task_state()
            if shield is None:
                action = backup.act(state, obs).action
            else:
                action, info = shield.step(obs, state)
                touched += sum(e is not None and not d for e, d in zip(info.envelope, done))
                assert all(s == "backup" for s in info.source)
            obs, _, term, trunc, env_info = env.step(action)
            success |= env_info["success"] & ~done
            done |= term | trunc
            if done.all():
                break
    finally:
        env.close()
        if shield is not None:
            shield.close()
    return success, touched


@pytest.mark.slow
@pytest.mark.parametrize("sim", ["mujoco", "pybullet"])
def test_the_fsm_under_the_envelope_is_never_clamped(sim: str) -> None:
    pytest.importorskip(sim)
    alone, _ = episodes(sim, "lift", shielded=False)
    shielded, touched = episodes(sim, "lift", shielded=True)
    assert touched == 0
    assert shielded.tolist() == alone.tolist() and shielded.all()
