"""robomimic-layout HDF5: writing, reading, schema check and obs-key mapping."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from safechem_core.datasets import (
    Episode,
    check_robomimic,
    file_sha256,
    parse_source,
    read_robomimic,
    resolve_obs_keys,
    write_robomimic,
)
from safechem_core.errors import ConfigError, DatasetError
from safechem_core.layout import OBS_SLICES


def _episodes(n: int = 3, seed: int = 0) -> list[Episode]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        t = 5 + i
        out.append(
            Episode(
                f"demo_{i}",
                rng.normal(size=(t, 29)),
                rng.normal(size=(t, 8)),
                rewards=np.arange(t, dtype=float),
            )
        )
    return out


def test_write_then_read_round_trips(tmp_path: Path) -> None:
    eps = _episodes()
    path = write_robomimic(
        tmp_path / "d.hdf5",
        eps,
        {"simulator": "mujoco", "task": "lift"},
        masks={"train": ["demo_0", "demo_2"], "valid": ["demo_1"]},
    )
    ds = check_robomimic(path)
    assert [e.name for e in ds.episodes] == ["demo_0", "demo_1", "demo_2"]
    for a, b in zip(eps, ds.episodes):
        np.testing.assert_array_equal(a.obs, b.obs)
        np.testing.assert_array_equal(a.actions, b.actions)
        np.testing.assert_array_equal(a.rewards, b.rewards)
        np.testing.assert_array_equal(b.next_obs[:-1], a.obs[1:])  # derived next_obs
        assert b.dones[-1] == 1 and b.dones[:-1].sum() == 0
    assert ds.env_args == {  # the SDK's keys and robomimic's env_name / type / env_kwargs
        "simulator": "mujoco",
        "task": "lift",
        "env_name": "safechem/Lift-v0",
        "type": 2,
        "env_kwargs": {"sim": "mujoco"},
    }
    assert ds.masks == {"train": ["demo_0", "demo_2"], "valid": ["demo_1"]}
    assert [e.name for e in ds.split("valid")] == ["demo_1"]
    assert ds.sha256 == file_sha256(path)
    with h5py.File(path, "r") as fh:  # the raw layout, as robomimic expects it
        assert fh["data"].attrs["total"] == 5 + 6 + 7
        assert json.loads(fh["data"].attrs["env_args"])["task"] == "lift"
        demo = fh["data/demo_1"]
        assert demo.attrs["num_samples"] == 6
        assert demo["obs/tcp_pose"].shape == (6, 7) and demo["next_obs/goal_pos"].shape == (6, 3)
        assert demo["actions"].shape == (6, 8) and demo["states"].shape == (6, 0)
        np.testing.assert_array_equal(
            demo["obs/joint_vel"][()], eps[1].obs[:, OBS_SLICES["joint_vel"]]
        )
        assert list(fh["mask/valid"][()]) == [b"demo_1"]


def test_demos_sorted_numerically_and_subset(tmp_path: Path) -> None:
    eps = [Episode(f"demo_{i}", np.zeros((2, 29)), np.zeros((2, 8))) for i in (10, 2, 1)]
    path = write_robomimic(tmp_path / "d.hdf5", eps, {})
    assert [e.name for e in read_robomimic(path).episodes] == ["demo_1", "demo_2", "demo_10"]
    assert [e.name for e in read_robomimic(path, demos=["demo_2"]).episodes] == ["demo_2"]


def _robomimic_style(path: Path) -> dict[str, np.ndarray]:
    """A file with robomimic's robot0_* keys and an (x, y, z, w) quaternion."""
    rng = np.random.default_rng(4)
    t = 4
    keys = {
        "robot0_eef_pos": rng.normal(size=(t, 3)),
        "robot0_eef_quat": rng.normal(size=(t, 4)),  # x, y, z, w
        "robot0_gripper_qpos": rng.normal(size=(t, 2)),
        "robot0_joint_pos": rng.normal(size=(t, 7)),
        "robot0_joint_vel": rng.normal(size=(t, 7)),
        "object": rng.normal(size=(t, 10)),
    }
    with h5py.File(path, "w") as fh:
        data = fh.create_group("data")
        data.attrs["total"] = t
        data.attrs["env_args"] = json.dumps({"env_name": "Lift"})
        demo = data.create_group("demo_0")
        demo.attrs["num_samples"] = t
        demo["actions"] = rng.normal(size=(t, 8))
        for k, v in keys.items():
            demo[f"obs/{k}"] = v
    return keys


MAPPING = {
    "tcp_pose": ["robot0_eef_pos", "robot0_eef_quat[3,0,1,2]"],
    "gripper": "robot0_gripper_qpos",
    "joint_pos": ["robot0_joint_pos"],
    "joint_vel": ["robot0_joint_vel"],
    "object_pos": ["object[0:3]"],
    "goal_pos": ["object[7:10]"],
}


def test_obs_keys_map_another_layout(tmp_path: Path) -> None:
    path = tmp_path / "rm.hdf5"
    keys = _robomimic_style(path)
    obs = read_robomimic(path, MAPPING).episodes[0].obs
    quat = keys["robot0_eef_quat"]
    np.testing.assert_array_equal(obs[:, 0:3], keys["robot0_eef_pos"])
    np.testing.assert_array_equal(obs[:, 3:7], quat[:, [3, 0, 1, 2]])  # (w, x, y, z)
    np.testing.assert_array_equal(obs[:, OBS_SLICES["object_pos"]], keys["object"][:, 0:3])
    np.testing.assert_array_equal(obs[:, OBS_SLICES["goal_pos"]], keys["object"][:, 7:10])
    np.testing.assert_array_equal(obs[:, OBS_SLICES["joint_vel"]], keys["robot0_joint_vel"])


def test_missing_key_names_file_demo_key_and_available(tmp_path: Path) -> None:
    path = tmp_path / "rm.hdf5"
    _robomimic_style(path)
    with pytest.raises(DatasetError) as err:
        read_robomimic(path)  # identity mapping: no 'tcp_pose' key in this file
    msg = str(err.value)
    assert str(path) in msg and "'demo_0'" in msg and "tcp_pose" in msg
    assert "robot0_eef_pos" in msg and "obs_keys" in msg


def test_wrong_width_and_bad_selection(tmp_path: Path) -> None:
    path = tmp_path / "rm.hdf5"
    _robomimic_style(path)
    with pytest.raises(DatasetError, match=r"block 'tcp_pose' .* gets 3 columns .* needs 7"):
        read_robomimic(path, {**MAPPING, "tcp_pose": ["robot0_eef_pos"]})
    with pytest.raises(DatasetError, match="out of range"):
        read_robomimic(
            path, {**MAPPING, "tcp_pose": ["robot0_eef_pos", "robot0_eef_quat[9,0,1,2]"]}
        )


def test_source_spec_parsing() -> None:
    assert parse_source("a").columns is None
    assert parse_source("a[3,0,1]").columns == (3, 0, 1)
    assert parse_source(" a[2:] ").columns == slice(2, None)
    for bad in ("a[x]", "a[1:2:3]", "a[]", "[1]", "a]"):
        with pytest.raises(ConfigError):
            parse_source(bad)
    with pytest.raises(ConfigError, match="unknown target block"):
        resolve_obs_keys({"eef": ["x"]})
    with pytest.raises(ConfigError, match="maps to no keys"):
        resolve_obs_keys({"gripper": []})


def test_schema_check_refuses_broken_files(tmp_path: Path) -> None:
    path = write_robomimic(tmp_path / "d.hdf5", _episodes(), {})
    with h5py.File(path, "a") as fh:
        fh["data"].attrs["total"] = 3
    with pytest.raises(DatasetError, match=r"attrs\['total'\] is 3"):
        check_robomimic(path)
    with h5py.File(path, "a") as fh:
        fh["data"].attrs["total"] = 18
        fh["data/demo_1"].attrs["num_samples"] = 99
    with pytest.raises(DatasetError, match="num_samples=99"):
        read_robomimic(path)
    with h5py.File(path, "a") as fh:
        fh["data/demo_1"].attrs["num_samples"] = 6
        del fh["data/demo_2/rewards"]
    with pytest.raises(DatasetError, match="demo 'demo_2' rewards"):
        check_robomimic(path)
    (tmp_path / "no.hdf5").write_bytes(b"not hdf5")
    with pytest.raises(DatasetError, match="not a readable HDF5"):
        read_robomimic(tmp_path / "no.hdf5")
    with pytest.raises(DatasetError, match="file not found"):
        read_robomimic(tmp_path / "absent.hdf5")
    with h5py.File(tmp_path / "empty.hdf5", "w") as fh:
        fh.create_group("other")
    with pytest.raises(DatasetError, match="no root group 'data'"):
        read_robomimic(tmp_path / "empty.hdf5")


def test_writer_validates_before_touching_the_file(tmp_path: Path) -> None:
    target = tmp_path / "d.hdf5"
    write_robomimic(target, _episodes(1), {})
    before = target.read_bytes()
    bad = [Episode("demo_0", np.zeros((3, 28)), np.zeros((3, 8)))]
    with pytest.raises(DatasetError, match=r"need \(T, 29\)"):
        write_robomimic(target, bad, {})
    with pytest.raises(DatasetError, match="unknown demos"):
        write_robomimic(target, _episodes(1), {}, masks={"valid": ["demo_7"]})
    with pytest.raises(DatasetError, match="named 'demo_0'"):
        write_robomimic(target, _episodes(1) * 2, {})
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.hdf5"]  # no temp files left


def test_episodes_as_mappings(tmp_path: Path) -> None:
    items = [{"obs": np.ones((2, 29)), "actions": np.ones((2, 8))}]
    ds = read_robomimic(write_robomimic(tmp_path / "m.hdf5", items, {"a": 1}))
    assert ds.episodes[0].name == "demo_0" and ds.n_samples == 2
