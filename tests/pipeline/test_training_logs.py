"""Training logs: TensorBoard scalars read back with TensorBoard's own reader; the report's
training curves and event files."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from safechem_core.pipeline.run_dir import RunDir
from safechem_core.pipeline.training_logs import read_member_logs, write_tensorboard

# as `safechem_core.ensemble.train.write_logs` writes them (valid_nll empty between evaluations)
CSV = """epoch,steps,train_nll,valid_nll,elapsed_s
1,50,8.03,,2.35
2,100,3.53,2.9,4.58
3,150,1.93,,6.87
"""


def _logs(root: Path, n_members: int = 2) -> Path:
    logs = root / "checkpoints" / "lift.logs"
    logs.mkdir(parents=True)
    for m in range(n_members):
        text = CSV.replace("8.03", f"{8.03 + m}")
        (logs / f"member_{m:02d}.csv").write_text(text, encoding="utf-8")
    return logs


def test_read_member_logs(tmp_path: Path) -> None:
    logs = read_member_logs(_logs(tmp_path))
    assert [log.name for log in logs] == ["member_00", "member_01"]
    assert logs[0].steps == [50, 100, 150] and logs[0].elapsed_s == [2.35, 4.58, 6.87]
    assert set(logs[0].scalars) == {"train_nll", "valid_nll"}
    assert logs[1].scalars["train_nll"][0] == pytest.approx(9.03)
    assert math.isnan(logs[0].scalars["valid_nll"][0]) and logs[0].scalars["valid_nll"][1] == 2.9
    assert read_member_logs(tmp_path / "none") == []


def _scalars(run_dir: Path) -> dict[str, list[tuple[int, float, float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run_dir))
    acc.Reload()
    return {
        tag: [(e.step, e.value, e.wall_time) for e in acc.Scalars(tag)]
        for tag in acc.Tags()["scalars"]
    }


def test_tensorboard_scalars_read_back(tmp_path: Path) -> None:
    pytest.importorskip("tensorboard")
    out = write_tensorboard(_logs(tmp_path), tmp_path / "tb")
    assert sorted(p.name for p in out.iterdir()) == ["member_00", "member_01"]
    got = _scalars(out / "member_01")
    assert [(s, round(v, 5)) for s, v, _ in got["train_nll"]] == [
        (50, 9.03), (100, 3.53), (150, 1.93),
    ]  # fmt: skip
    assert [(s, round(v, 5)) for s, v, _ in got["valid_nll"]] == [(100, 2.9)]  # empty: no point
    assert [w for _, _, w in got["train_nll"]] == pytest.approx([2.35, 4.58, 6.87])
    # a rewrite replaces the runs as a whole (no events of an older run left beside)
    (tmp_path / "checkpoints" / "lift.logs" / "member_01.csv").unlink()
    write_tensorboard(tmp_path / "checkpoints" / "lift.logs", out)
    assert sorted(p.name for p in out.iterdir()) == ["member_00"]
    assert not list(tmp_path.glob(".tb.*"))


def test_report_shows_training_curves_and_writes_tensorboard(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from safechem_core.pipeline.report import build_report

    _logs(tmp_path)
    page = build_report(RunDir(tmp_path)).read_text(encoding="utf-8")
    assert "<h2>Training</h2>" in page
    assert 'alt="training__lift.png" src="data:image/png;base64,' in page
    assert (tmp_path / "figures" / "training__lift.png").stat().st_size > 1000
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        assert "safechem-shield[tensorboard]" in page
    else:
        assert "tensorboard --logdir" in page
        assert _scalars(tmp_path / "tensorboard" / "lift" / "member_00")["train_nll"]


def test_atomic_dir_refuses_a_file_and_keeps_the_old_dir_on_error(tmp_path: Path) -> None:
    from safechem_core.atomic import atomic_dir
    from safechem_core.errors import ConfigError

    (tmp_path / "f").write_text("x")
    with pytest.raises(ConfigError, match="not a directory"), atomic_dir(tmp_path / "f"):
        pass
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "old").write_text("kept")
    with pytest.raises(RuntimeError), atomic_dir(tmp_path / "d") as tmp:
        (tmp / "new").write_text("half")
        raise RuntimeError("writer failed")
    assert [p.name for p in (tmp_path / "d").iterdir()] == ["old"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d", "f"]
