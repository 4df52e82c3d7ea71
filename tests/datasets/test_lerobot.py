"""LeRobot export: the v3.0 layout, a round trip through our reader (and LeRobot's, where it is
installed), rollout extras, several data files, and refusals."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from safechem_core.datasets import Episode, file_sha256, lerobot, write_robomimic
from safechem_core.datasets.lerobot import export_lerobot, read_lerobot
from safechem_core.errors import ConfigError, DatasetError

pytest.importorskip("pyarrow")
pytest.importorskip("pandas")

MASKS = {"train": ["demo_0", "demo_2"], "valid": ["demo_1"]}


def _demos(tmp_path: Path, n: int = 3) -> tuple[Path, list[Episode]]:
    rng = np.random.default_rng(3)
    eps = []
    for i in range(n):
        t = 4 + 2 * i
        eps.append(
            Episode(
                f"demo_{i}",
                rng.normal(size=(t, 29)),
                rng.normal(size=(t, 8)),
                rewards=rng.normal(size=t),
                states=rng.normal(size=(t, 40)) * 1e6,  # float64 survives exactly
            )
        )
    path = write_robomimic(tmp_path / "demos.hdf5", eps, {"simulator": "mujoco", "task": "lift"},
                           masks=MASKS if n == 3 else None)  # fmt: skip
    return path, eps


def test_round_trip_demos(tmp_path: Path) -> None:
    src, eps = _demos(tmp_path)
    digest = file_sha256(src)
    out = export_lerobot(src, tmp_path / "lr")
    assert file_sha256(src) == digest  # the input is read only
    ds = read_lerobot(out)
    info = ds.info
    assert info["codebase_version"] == "v3.0" and info["fps"] == 50
    assert info["total_episodes"] == 3 and info["total_frames"] == sum(e.length for e in eps)
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["splits"] == {"train": "0:3"} and info["video_path"] is None
    feats = info["features"]
    assert feats["observation.state"]["shape"] == [29] and feats["action"]["shape"] == [8]
    assert feats["observation.sim_state"] == {
        "dtype": "float64", "shape": [40], "names": feats["observation.sim_state"]["names"],
        "fps": 50,
    }  # fmt: skip
    assert feats["observation.state"]["names"][:3] == ["tcp_pose.0", "tcp_pose.1", "tcp_pose.2"]
    assert ds.tasks == ["lift"]
    index0 = 0
    for i, ep in enumerate(eps):
        got = ds.episode(i)
        np.testing.assert_array_equal(got["observation.state"], ep.obs.astype(np.float32))
        np.testing.assert_array_equal(got["action"], ep.actions.astype(np.float32))
        np.testing.assert_array_equal(got["next.reward"], ep.rewards.astype(np.float32))
        np.testing.assert_array_equal(got["observation.sim_state"], ep.states)
        done = np.zeros(ep.length, bool)
        done[-1] = True
        np.testing.assert_array_equal(got["next.done"], done)
        np.testing.assert_array_equal(got["frame_index"], np.arange(ep.length))
        np.testing.assert_allclose(got["timestamp"], np.arange(ep.length) / 50, rtol=1e-6)
        np.testing.assert_array_equal(got["index"], index0 + np.arange(ep.length))
        assert np.all(got["episode_index"] == i) and np.all(got["task_index"] == 0)
        row = ds.episodes[i]
        assert (row["episode_index"], row["length"], row["tasks"]) == (i, ep.length, ["lift"])
        assert (row["dataset_from_index"], row["dataset_to_index"]) == (index0, index0 + ep.length)
        assert row["robomimic/demo"] == ep.name
        assert row["robomimic/masks"] == [k for k, v in MASKS.items() if ep.name in v]
        mean = ep.actions.astype(np.float32).astype(np.float64).mean(0)
        np.testing.assert_allclose(row["stats/action/mean"], mean)
        index0 += ep.length
    every = np.concatenate([e.obs for e in eps]).astype(np.float32).astype(np.float64)
    stats = ds.stats["observation.state"]
    np.testing.assert_allclose(stats["mean"], every.mean(0))
    np.testing.assert_allclose(stats["q50"], np.quantile(every, 0.5, axis=0))
    assert stats["count"] == [every.shape[0]]
    assert set(stats) == {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}
    meta = json.loads((out / "meta" / "safechem.json").read_text())
    assert meta["env_args"]["task"] == "lift" and meta["env_args"]["type"] == 2


def test_tasks_parquet_is_pandas_indexed_by_task(tmp_path: Path) -> None:
    import pandas as pd

    src, _ = _demos(tmp_path)
    out = export_lerobot(src, tmp_path / "lr", task="lift the flask")
    tasks = pd.read_parquet(out / "meta" / "tasks.parquet")  # as lerobot's load_tasks does
    assert list(tasks.index) == ["lift the flask"] and tasks.index.name == "task"
    assert tasks.loc["lift the flask"].task_index == 0


def test_large_exports_split_into_files(tmp_path: Path, monkeypatch: Any) -> None:
    src, eps = _demos(tmp_path, n=5)
    monkeypatch.setattr(lerobot, "DATA_FILE_SIZE_MB", 1e-5)  # ~10 bytes: one episode a file
    monkeypatch.setattr(lerobot, "CHUNKS_SIZE", 2)  # two files a chunk directory
    out = export_lerobot(src, tmp_path / "lr")
    files = sorted(p.relative_to(out).as_posix() for p in (out / "data").rglob("*.parquet"))
    assert files == [
        "data/chunk-000/file-000.parquet", "data/chunk-000/file-001.parquet",
        "data/chunk-001/file-000.parquet", "data/chunk-001/file-001.parquet",
        "data/chunk-002/file-000.parquet",
    ]  # fmt: skip
    ds = read_lerobot(out)
    assert [(r["data/chunk_index"], r["data/file_index"]) for r in ds.episodes] == [
        (0, 0), (0, 1), (1, 0), (1, 1), (2, 0),
    ]  # fmt: skip
    for i, ep in enumerate(eps):
        np.testing.assert_array_equal(ds.episode(i)["action"], ep.actions.astype(np.float32))


@pytest.mark.usefixtures("host")
def test_rollouts_export_variance_and_outcomes(tmp_path: Path) -> None:
    from safechem_core.pipeline.config import PipelineConfig
    from safechem_core.pipeline.rollouts import collect_rollouts, load_rollouts

    cfg = PipelineConfig(rollouts={"n_episodes": 6, "n_envs": 3, "seed": 2})
    src = collect_rollouts(cfg, "toy", "toy", 3, tmp_path / "ro.hdf5")
    ro = load_rollouts(src)
    ds = read_lerobot(export_lerobot(src, tmp_path / "lr"))
    assert ds.info["features"]["observation.ensemble_variance"]["shape"] == [8]
    assert ds.tasks == ["toy"]
    for i, row in enumerate(ds.episodes):
        assert row["safechem/success"] == bool(ro.success[i])
        assert row["safechem/seed"] == int(ro.seed[i])
        assert row["safechem/violation_kind"] == (ro.violation_kind[i] or "")
        assert ("success" in row["robomimic/masks"]) == bool(ro.success[i])
        np.testing.assert_array_equal(
            ds.episode(i)["observation.ensemble_variance"], ro.sigma2[i].astype(np.float32)
        )
        assert ds.episode(i)["observation.sim_state"].shape == (ro.length[i], 40)


def test_refusals(tmp_path: Path) -> None:
    src, _ = _demos(tmp_path)
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "keep.txt").write_text("x")
    with pytest.raises(ConfigError, match=r"OUT_DIR .*not an empty directory.*Fix"):
        export_lerobot(src, busy)
    assert (busy / "keep.txt").read_text() == "x"
    with pytest.raises(ConfigError, match=r"contains the input"):
        export_lerobot(src, tmp_path)  # would hold the input: refused before looking inside
    with pytest.raises(DatasetError, match="file not found"):
        export_lerobot(tmp_path / "missing.hdf5", tmp_path / "lr")
    with pytest.raises(ConfigError, match="--fps"):
        export_lerobot(src, tmp_path / "lr", fps=0)
    assert not (tmp_path / "lr").exists()
    assert not list(tmp_path.glob(".lr.*.tmp"))  # nothing half-written left behind
    (tmp_path / "empty").mkdir()
    assert export_lerobot(src, tmp_path / "empty").is_dir()  # an empty directory is fine


def test_lerobot_itself_loads_the_export(tmp_path: Path) -> None:
    """LeRobot's own reader, where it is installed (it is not beside the SDK's torch pin)."""
    try:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
    except ImportError:
        pytest.skip("lerobot is not installed (no release installs with torch 2.13)")
    src, eps = _demos(tmp_path)
    out = export_lerobot(src, tmp_path / "lr")
    ds = LeRobotDataset("local/safechem-lift", root=out)
    assert ds.num_episodes == 3 and ds.num_frames == sum(e.length for e in eps)
    first = ds[0]
    np.testing.assert_allclose(first["observation.state"].numpy(), eps[0].obs[0], rtol=1e-6)
    np.testing.assert_allclose(first["action"].numpy(), eps[0].actions[0], rtol=1e-6)
    last = ds[len(ds) - 1]
    np.testing.assert_allclose(last["action"].numpy(), eps[-1].actions[-1], rtol=1e-6)
