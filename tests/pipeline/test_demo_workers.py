"""The demo spreads its work over the cores unasked: demonstrations and evaluation cells."""

from __future__ import annotations

import pytest

from safechem_core import demos, workers
from safechem_core.pipeline.demo import DemoSizes, make_demos_and_train, real_config, toy_config
from safechem_core.pipeline.run_dir import RunDir


@pytest.mark.parametrize(("cores", "expected"), [(1, 1), (2, 2), (16, workers.DEFAULT_MAX_WORKERS)])
def test_the_real_demo_runs_its_cells_in_one_worker_a_core(
    tmp_path, monkeypatch: pytest.MonkeyPatch, cores: int, expected: int
) -> None:
    monkeypatch.setattr(workers.os, "cpu_count", lambda: cores)
    assert workers.default_workers() == expected
    cfg = real_config(RunDir(tmp_path / "run"), ["mujoco"], ["lift"], DemoSizes())
    assert cfg.executor.kind == "local" and cfg.executor.workers == expected
    # the toy chain stays in this process: its cells take milliseconds, a worker seconds
    assert toy_config().executor.workers == 0


def test_the_demonstrations_are_collected_in_the_workers_asked_for(
    tmp_path, monkeypatch: pytest.MonkeyPatch
) -> None:
    asked: list[int] = []

    class Stop(Exception):
        pass

    def collect(*args: object, workers: int, **kwargs: object) -> None:
        asked.append(workers)
        raise Stop

    monkeypatch.setattr(demos, "collect_demos", collect)
    for n in (1, 3):
        with pytest.raises(Stop):
            make_demos_and_train(
                RunDir(tmp_path / f"run{n}"), "mujoco", ["lift"], DemoSizes(), lambda _: None,
                progress=False, workers=n,
            )  # fmt: skip
    assert asked == [1, 3]
