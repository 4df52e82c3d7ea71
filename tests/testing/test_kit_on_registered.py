"""The conformance kit runs on every registered component, as Gymnasium runs check_env.

A new registration without kit coverage fails `test_every_registration_is_covered`: add it to
a table below, or to `COVERED_ELSEWHERE` with the test that runs the kit on it.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

import safechem_core
from safechem_core.plugins import get_host
from safechem_core.testing import (
    check_backup_controller,
    check_calibrator,
    check_estimator,
    check_simulator,
    check_switcher,
)

ROOT = Path(__file__).resolve().parents[2]

#: components whose kit run needs an artifact or heavy setup; the test that covers each
COVERED_ELSEWHERE: dict[tuple[str, str], str] = {
    (
        "estimator",
        "bc-rnn-ensemble",
    ): "tests/ensemble/test_checkpoint.py (needs a trained checkpoint)",
    ("estimator", "policy-ensemble"): "tests/policies/test_policy_adapters.py (needs a policy)",
    ("estimator", "sampled-policy"): "tests/policies/test_policy_adapters.py (needs a policy)",
    ("simulator", "mujoco"): "tests/mujoco/test_mujoco_env.py (every task)",
    ("simulator", "pybullet"): "tests/pybullet/test_pybullet_env.py (every task)",
    ("backup", "fsm"): "tests/fsm/test_fsm_sim.py (every task)",
    ("backup", "fsm-demo"): "tests/fsm/test_fsm_sim.py (every task)",
}

#: simulators checked here, with the tasks they serve
SIMULATOR_TASKS: dict[str, list[str]] = {"toy": ["toy"]}

#: backups checked here, with an env of a task they serve
BACKUP_ENVS: dict[str, Callable[[], safechem_core.TaskEnv]] = {
    "toy": lambda: safechem_core.make_env("toy", "toy", n_envs=2, seed=0),
    "hold": lambda: safechem_core.make_env("toy", "toy", n_envs=2, seed=0),
}

ESTIMATORS_HERE = {"toy", "toy-risky"}


def _registered(kind: str) -> list[str]:
    names = get_host().available(kind)
    assert isinstance(names, list)
    return names


def test_every_registration_is_covered() -> None:
    covered = set(COVERED_ELSEWHERE)
    covered |= {("simulator", n) for n in SIMULATOR_TASKS}
    covered |= {("backup", n) for n in BACKUP_ENVS}
    covered |= {("estimator", n) for n in ESTIMATORS_HERE}
    covered |= {("calibrator", n) for n in _registered("calibrator")}
    covered |= {("switcher", n) for n in _registered("switcher")}
    for path in COVERED_ELSEWHERE.values():
        test_file = ROOT / path.split(" ")[0]
        assert test_file.is_file(), f"{path}: no such test file"
        assert "check_" in test_file.read_text(), f"{path} does not run the conformance kit"
    for kind in ("simulator", "estimator", "backup"):
        for name in _registered(kind):
            assert (kind, name) in covered, (
                f"{kind} {name!r} is registered but no test runs the kit on it"
            )


@pytest.mark.parametrize("name", _registered("calibrator"))
def test_calibrators(name: str) -> None:
    check_calibrator(lambda: safechem_core.create("calibrator", name))


@pytest.mark.parametrize("name", _registered("switcher"))
def test_switchers(name: str) -> None:
    check_switcher(lambda: safechem_core.create("switcher", name))


@pytest.mark.parametrize(
    ("name", "task"),
    [(n, t) for n in _registered("simulator") if n in SIMULATOR_TASKS for t in SIMULATOR_TASKS[n]],
)
def test_simulators(name: str, task: str) -> None:
    check_simulator(lambda: safechem_core.make_env(name, task, n_envs=2, seed=0))


@pytest.mark.parametrize("name", [n for n in _registered("estimator") if n in ESTIMATORS_HERE])
def test_estimators(name: str) -> None:
    check_estimator(lambda: safechem_core.create("estimator", name))


@pytest.mark.parametrize("name", [n for n in _registered("backup") if n in BACKUP_ENVS])
def test_backups(name: str) -> None:
    check_backup_controller(lambda: safechem_core.create("backup", name), BACKUP_ENVS[name])
