"""`safechem-shield calibrate` end to end on tmp .npz / HDF5 files, and its error path."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from safechem_core.calibration import kde_fit
from safechem_core.cli import main
from safechem_core.schemas import Thresholds


def episodes(rng: np.random.Generator, n: int = 12, a: int = 8) -> list[np.ndarray]:
    """Ragged episodes (T_e, A) of positive variances."""
    return [rng.lognormal(-4.0, 0.7, size=(int(rng.integers(20, 40)), a)) for _ in range(n)]


@pytest.fixture
def data() -> tuple[list[np.ndarray], np.ndarray]:
    rng = np.random.default_rng(42)
    eps = episodes(rng)
    success = np.array([True, False] * 6)
    return eps, success


def expected(eps: list[np.ndarray], success: np.ndarray, comps: list[int], method: str = "exact"):
    rows = np.concatenate([e for e, ok in zip(eps, success) if ok])
    return kde_fit([rows[:, c] for c in comps], (0.9, 0.95, 0.99), method)


def padded(eps: list[np.ndarray]) -> np.ndarray:
    horizon = max(len(e) for e in eps)
    out = np.zeros((len(eps), horizon, eps[0].shape[1]))
    for i, e in enumerate(eps):
        out[i, : len(e)] = e
    return out


def test_padded_npz(tmp_path: Path, data, capsys) -> None:
    eps, success = data
    src = tmp_path / "roll.npz"
    np.savez(src, sigma2=padded(eps), success=success, estimator_key=np.array("feedbeef"))
    out = tmp_path / "th.json"
    assert main(["calibrate", str(src), "--out", str(out)]) == 0
    rec = Thresholds.load(out)
    ref = expected(eps, success, list(range(7)))
    assert rec.components == list(range(7))  # the 7 arm joints of 8 action components
    np.testing.assert_allclose(rec.theta, ref.theta, rtol=1e-12)
    assert rec.n_samples == ref.n_samples.tolist()
    assert rec.estimator_key == "feedbeef" and rec.method == "exact"
    text = capsys.readouterr().out
    assert "6 successful of 12 episodes" in text and f"wrote {out}" in text


def test_flat_npz_with_options(tmp_path: Path, data) -> None:
    eps, success = data
    src = tmp_path / "flat.npz"
    np.savez(
        src,
        sigma2=np.concatenate(eps),
        episode=np.concatenate([np.full(len(e), i) for i, e in enumerate(eps)]),
        success=success,
    )
    out = tmp_path / "th.json"
    argv = [
        "calibrate",
        str(src),
        "--out",
        str(out),
        "--quantiles",
        "0.8,0.97",
        "--method",
        "binned",
        "--components",
        "1,3",
        "--estimator-key",
        "abc",
    ]
    assert main(argv) == 0
    rec = Thresholds.load(out)
    rows = np.concatenate([e for e, ok in zip(eps, success) if ok])
    ref = kde_fit([rows[:, 1], rows[:, 3]], (0.8, 0.97), "binned")
    assert rec.quantiles == [0.8, 0.97] and rec.components == [1, 3]
    np.testing.assert_allclose(rec.theta, ref.theta, rtol=1e-12)
    assert rec.estimator_key == "abc" and rec.method == "binned"


def test_hdf5(tmp_path: Path, data) -> None:
    eps, success = data
    src = tmp_path / "roll.hdf5"
    with h5py.File(src, "w") as fh:
        fh.attrs["estimator_key"] = "c0ffee"
        for i, (e, ok) in enumerate(zip(eps, success)):
            g = fh.create_group(f"data/demo_{i}")
            g.create_dataset("sigma2", data=e[:, :5])
            g.attrs["success"] = bool(ok)
    out = tmp_path / "th.json"
    assert main(["calibrate", str(src), "--out", str(out)]) == 0
    rec = Thresholds.load(out)
    ref = expected([e[:, :5] for e in eps], success, list(range(5)))
    assert rec.components == [0, 1, 2, 3, 4]  # all components when A < 7
    np.testing.assert_allclose(rec.theta, ref.theta, rtol=1e-12)
    assert rec.estimator_key == "c0ffee"


def _write_npz(path: Path, **arrays) -> Path:
    np.savez(path, **arrays)
    return path


@pytest.mark.parametrize(
    ("make", "extra", "match"),
    [
        (lambda p: p.write_bytes(b"not an archive"), [], "neither an .npz archive nor an HDF5"),
        (lambda p: _write_npz(p, success=np.ones(2, bool)), [], "missing key 'sigma2'"),
        (
            lambda p: _write_npz(p, sigma2=np.ones((5, 3)), success=np.ones(2, bool)),
            [],
            "the key 'episode' is missing",
        ),
        (
            lambda p: _write_npz(p, sigma2=np.ones((2, 5, 3)), success=np.ones(3, bool)),
            [],
            r"success has shape \(3,\), expected \(2,\)",
        ),
        (
            lambda p: _write_npz(p, sigma2=np.ones(4), success=np.ones(1, bool)),
            [],
            r"sigma2 has shape \(4,\)",
        ),
        (
            lambda p: _write_npz(p, sigma2=np.ones((2, 5, 3)), success=np.zeros(2, bool)),
            [],
            r"no successful episodes \(0 of 2\)",
        ),
        (
            lambda p: _write_npz(p, sigma2=np.ones((2, 5, 3)), success=np.ones(2, bool)),
            [],
            "component 0: all 10 positive samples equal 1",
        ),
        (
            lambda p: _write_npz(p, sigma2=np.ones((2, 5, 3)), success=np.ones(2, bool)),
            ["--components", "0,5"],
            "component 5 does not exist",
        ),
        (
            lambda p: _write_npz(p, sigma2=np.ones((2, 5, 3)), success=np.ones(2, bool)),
            ["--quantiles", "0.9,high"],
            "--quantiles '0.9,high' is not",
        ),
        (
            lambda p: _write_npz(p, sigma2=np.ones((2, 5, 3)), success=np.ones(2, bool)),
            ["--method", "fast"],
            "field 'method'",
        ),
        (
            lambda p: _write_npz(
                p,
                sigma2=np.ones((2, 5, 3)),
                success=np.ones(2, bool),
                estimator_key=np.array("aaa"),
            ),
            ["--estimator-key", "bbb"],
            "disagrees with",
        ),
    ],
)
def test_bad_input_exits_2_with_one_paragraph(tmp_path: Path, make, extra, match, capsys) -> None:
    src = tmp_path / "bad.npz"
    make(src)
    out = tmp_path / "th.json"
    assert main(["calibrate", str(src), "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("safechem-shield calibrate: error: ")
    assert "Traceback" not in err
    import re

    assert re.search(match, err), err
    assert not out.exists()


def test_missing_file_and_bad_hdf5(tmp_path: Path, capsys) -> None:
    assert main(["calibrate", str(tmp_path / "nope.npz")]) == 2
    assert "file not found" in capsys.readouterr().err
    src = tmp_path / "bad.h5"
    with h5py.File(src, "w") as fh:
        fh.create_group("data/demo_0").create_dataset("sigma2", data=np.ones((3, 2)))
    assert main(["calibrate", str(src)]) == 2
    err = capsys.readouterr().err
    assert "data/demo_0 has no attribute 'success'" in err and str(src) in err
    assert "Traceback" not in err


def test_output_is_valid_json(tmp_path: Path, data) -> None:
    eps, success = data
    src = tmp_path / "roll.npz"
    np.savez(src, sigma2=padded(eps), success=success)
    out = tmp_path / "sub" / "th.json"
    assert main(["calibrate", str(src), "--out", str(out), "--components", "0"]) == 0
    body = json.loads(out.read_text())
    assert body["components"] == [0] and body["estimator_key"] is None
