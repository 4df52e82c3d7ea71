"""`safechem-shield demos`: robomimic layout, schema check, exact replay, worker independence."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import safechem_core as sc
from safechem_core.cli import main
from safechem_core.datasets import check_robomimic
from safechem_core.demos import STATE_DIM, replay_demo
from safechem_core.layout import OBS_BLOCKS

h5py = pytest.importorskip("h5py")
pytest.importorskip("casadi")

needs_mujoco = pytest.mark.skipif(
    "mujoco" not in sc.available("simulator"), reason="mujoco simulator not registered"
)


@pytest.mark.sim
@needs_mujoco
def test_demos_writes_robomimic_layout_that_replays_exactly(tmp_path: Path) -> None:
    out = tmp_path / "lift.hdf5"
    rc = main(["collect-demos", "--sims", "mujoco", "--tasks", "lift", "--demos", "3",
               "--out", str(out), "--n-envs", "3", "--seed", "4", "--no-progress"])  # fmt: skip
    assert rc == 0
    with h5py.File(out, "r") as fh:
        data = fh["data"]
        env_args = json.loads(data.attrs["env_args"])
        assert env_args["simulator"] == "mujoco" and env_args["task"] == "lift"
        assert "config" in env_args and "replay" in env_args
        names = sorted(k for k in data.keys() if k.startswith("demo_"))
        assert names == ["demo_0", "demo_1", "demo_2"]
        total = 0
        for name in names:
            g = data[name]
            t = int(g.attrs["num_samples"])
            total += t
            assert g["actions"].shape == (t, 8)
            assert g["rewards"].shape == (t,) and g["dones"].shape == (t,)
            assert g["dones"][-1] == 1
            assert g["states"].shape == (t, STATE_DIM)
            obs = np.concatenate([g["obs"][k][()] for k, _ in OBS_BLOCKS], axis=1)
            nxt = np.concatenate([g["next_obs"][k][()] for k, _ in OBS_BLOCKS], axis=1)
            assert obs.shape == (t, 29)
            for k, w in OBS_BLOCKS:
                assert g["obs"][k].shape == (t, w)
            np.testing.assert_array_equal(obs[1:], nxt[:-1])  # next_obs is the next obs
        assert int(data.attrs["total"]) == total
        train = [v.decode() for v in fh["mask/train"][()]]
        valid = [v.decode() for v in fh["mask/valid"][()]]
        assert sorted(train + valid) == names and valid
    check_robomimic(out)  # the datasets package's schema check
    got, recorded = replay_demo(out, "demo_1")
    np.testing.assert_array_equal(got, recorded)  # deterministic engine: bit-exact


@pytest.mark.sim
@needs_mujoco
@pytest.mark.slow
def test_same_seed_same_file_contents_whatever_the_workers(tmp_path: Path) -> None:
    a, b = tmp_path / "a.hdf5", tmp_path / "b.hdf5"
    common = ["--sims", "mujoco", "--tasks", "lift", "--demos", "2", "--n-envs", "2", "--seed", "9",
              "--no-progress"]  # fmt: skip
    assert main(["collect-demos", *common, "--out", str(a), "--workers", "1"]) == 0
    assert main(["collect-demos", *common, "--out", str(b), "--workers", "2"]) == 0
    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        assert fa["data"].attrs["env_args"] == fb["data"].attrs["env_args"]
        for name in ("demo_0", "demo_1"):
            for key in ("actions", "states", "obs/joint_pos", "obs/object_pos"):
                np.testing.assert_array_equal(fa["data"][name][key][()], fb["data"][name][key][()])


def test_bad_policy_config_is_a_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc = main(["collect-demos", "--sims", "mujoco", "--tasks", "lift", "--demos", "1", "--out",
               str(tmp_path / "x.hdf5"), "--policy-config", "{seed: 1}"])  # fmt: skip
    assert rc == 2
    err = capsys.readouterr().err
    assert "--policy-config" in err and "Fix" in err
    assert not (tmp_path / "x.hdf5").exists()


def test_asking_for_zero_demos_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc = main(["collect-demos", "--sims", "toy", "--tasks", "lift", "--demos", "0", "--out",
               str(tmp_path / "x.hdf5")])  # fmt: skip
    assert rc == 2 and "at least one" in capsys.readouterr().err


@pytest.mark.slow
def test_collection_keeps_successes_in_episode_order_whatever_the_workers(tmp_path: Path) -> None:
    from safechem_core.demos import collect_demos, collect_episodes

    eps, counts = collect_episodes("toy", "toy", 5, seed=1, n_envs=3, policy="toy",
                                   keep_failures=True)  # fmt: skip
    assert [e.episode for e in eps] == sorted(e.episode for e in eps)
    assert sum(e.success for e in eps) == 5 and counts["attempts"] == len(eps)
    a, b = tmp_path / "a.hdf5", tmp_path / "b.hdf5"
    ra = collect_demos("toy", "toy", 5, a, seed=1, n_envs=3, policy="toy", workers=1)
    rb = collect_demos("toy", "toy", 5, b, seed=1, n_envs=3, policy="toy", workers=2)
    assert ra.n_demos == rb.n_demos == 5
    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        assert fa["data"].attrs["env_args"] == fb["data"].attrs["env_args"]
        for k in range(5):
            for key in ("actions", "states", "obs/tcp_pose", "next_obs/object_pos"):
                np.testing.assert_array_equal(
                    fa[f"data/demo_{k}/{key}"][()], fb[f"data/demo_{k}/{key}"][()]
                )
    check_robomimic(a)
