"""`safechem-shield export --format lerobot`: writes the dataset; bad input exits 2 (no
traceback)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from safechem_core.cli import main
from safechem_core.datasets import Episode, write_robomimic

pytest.importorskip("pyarrow")
pytest.importorskip("pandas")


def _src(tmp_path: Path) -> Path:
    eps = [Episode(f"demo_{i}", np.zeros((3, 29)), np.ones((3, 8))) for i in range(2)]
    return write_robomimic(tmp_path / "d.hdf5", eps, {"simulator": "toy", "task": "toy"})


def test_export_lerobot_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "lr"
    rc = main(["export", "--format", "lerobot", str(_src(tmp_path)), str(out), "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["episodes"] == 2 and summary["frames"] == 6
    assert summary["codebase_version"] == "v3.0"
    assert (out / "meta" / "info.json").is_file()


def test_export_bad_input_exits_2_without_traceback(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc = main(["export", "--format", "lerobot", str(tmp_path / "nope.hdf5"), str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and "file not found" in err and "Traceback" not in err
    src = _src(tmp_path)
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    rc = main(["export", "--format", "lerobot", str(src), str(tmp_path / "full")])
    err = capsys.readouterr().err
    assert rc == 2 and "not an empty directory" in err and "Traceback" not in err
    with pytest.raises(SystemExit) as exc:  # argparse: an unknown format is a usage error
        main(["export", "--format", "zarr", str(src), str(tmp_path / "o")])
    assert exc.value.code == 2
