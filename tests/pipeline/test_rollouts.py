"""Rollouts: the batched loop refills finished envs; results do not depend on n_envs."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from safechem_core.datasets import read_robomimic
from safechem_core.pipeline.config import PipelineConfig
from safechem_core.pipeline.rollouts import collect_rollouts, load_rollouts
from safechem_core.pipeline.runner import EnsemblePolicy, run_episodes
from safechem_core.plugins import create


def _run(n_envs: int, seeds: list[int]) -> list:
    env = create("simulator", "toy", task="toy", n_envs=n_envs)
    est = create("estimator", "toy-risky", n_members=4)
    return run_episodes(env, EnsemblePolicy(est), seeds, record=True)


@pytest.mark.usefixtures("host")
def test_results_do_not_depend_on_n_envs() -> None:
    seeds = list(range(100, 123))
    ref = _run(1, seeds)
    assert [r.seed for r in ref] == seeds
    assert not all(r.success for r in ref) and any(r.success for r in ref)
    for n in (4, 16, 40):
        other = _run(n, seeds)
        for a, b in zip(ref, other):
            assert (a.seed, a.success, a.violation_kind, a.length) == (
                b.seed,
                b.success,
                b.violation_kind,
                b.length,
            )
            np.testing.assert_array_equal(a.sigma2, b.sigma2)
            np.testing.assert_array_equal(a.obs, b.obs)


@pytest.mark.usefixtures("host")
def test_run_in_makes_runs_and_closes_its_own_env(monkeypatch: pytest.MonkeyPatch) -> None:
    import safechem_core
    from safechem_core.pipeline.runner import run_in

    made: list = []
    closed: list = []
    real = safechem_core.make_env

    def spy(*args, **kw):  # the envs run_in makes, each close counted
        env = real(*args, **kw)
        inner = env.close
        env.close = lambda: (closed.append(env), inner())[1]
        made.append(env)
        return env

    monkeypatch.setattr(safechem_core, "make_env", spy)
    seeds = [7, 8, 9]
    est = create("estimator", "toy-risky", n_members=4)
    got = run_in("toy", "toy", EnsemblePolicy(est), seeds, record=True)
    ref = _run(1, seeds)
    assert [r.seed for r in got] == seeds
    for a, b in zip(got, ref):
        np.testing.assert_array_equal(a.actions, b.actions)
    assert len(made) == 1 and made[0].n_envs == 3  # no more envs than seeds
    assert closed == made

    class Broken(EnsemblePolicy):
        def step(self, obs, state):
            raise RuntimeError("policy broke")

    with pytest.raises(RuntimeError, match="policy broke"):
        run_in("toy", "toy", Broken(est), seeds, n_envs=2)
    assert len(made) == 2 and closed == made  # closed on the error too


@pytest.mark.usefixtures("host")
def test_episode_i_is_the_single_env_episode_of_seed_i() -> None:
    """Each refilled slot runs exactly what a fresh one-env reset with that seed runs."""
    batch = _run(3, [7, 8, 9, 10, 11])
    for r in batch:
        alone = _run(1, [r.seed])[0]
        np.testing.assert_array_equal(alone.actions, r.actions)


@pytest.mark.usefixtures("host")
def test_rollouts_file_is_robomimic_plus_extras(tmp_path) -> None:
    cfg = PipelineConfig(rollouts={"n_episodes": 9, "n_envs": 4, "seed": 5})
    path = collect_rollouts(cfg, "toy", "toy", 3, tmp_path / "ro.hdf5")
    ds = read_robomimic(path)  # the robomimic reader accepts it
    assert len(ds.episodes) == 9
    ro = load_rollouts(path)
    assert ro.seed.tolist() == list(range(5, 14))
    with h5py.File(path, "r") as fh:
        data = fh["data"]
        # the estimator binding is on the root, where spec/CALIBRATION.md and the reader look
        assert fh.attrs["estimator_key"].endswith("+members=3")
        assert "estimator_key" not in data.attrs
        assert "checkpoint_hash" not in fh.attrs  # the old name is read, never written
        assert ro.estimator_key == fh.attrs["estimator_key"]
        for i in range(9):
            g = data[f"demo_{i}"]
            t = int(g.attrs["length"])
            assert g["actions"].shape == (t, 8)
            assert g["sigma2"].shape == (t, 8)
            assert g["member_actions"].shape == (t, 3, 8)
            # sigma2 is the members' population variance (paper Eq. 2), recomputed here
            m = g["member_actions"][()]
            np.testing.assert_allclose(g["sigma2"][()], m.var(axis=1), atol=1e-15)
            assert bool(g.attrs["success"]) == (g.attrs["violation_kind"] == "") or (
                not g.attrs["success"]
            )


@pytest.mark.usefixtures("host")
def test_rollouts_have_outcome_masks_and_states(tmp_path) -> None:
    from safechem_core.datasets.env_meta import ROBOMIMIC_GYM_TYPE
    from safechem_core.demos import STATE_COLUMNS, STATE_DIM
    from safechem_core.layout import OBS_SLICES

    cfg = PipelineConfig(rollouts={"n_episodes": 9, "n_envs": 4, "seed": 5})
    path = collect_rollouts(cfg, "toy", "toy", 3, tmp_path / "ro.hdf5")
    ds = read_robomimic(path)
    by_name = {ep.name: ep for ep in ds.episodes}
    with h5py.File(path, "r") as fh:  # robomimic's filter keys: byte strings of demo names
        raw = {k: [v.decode() for v in fh["mask"][k][()]] for k in fh["mask"]}
        success = {n: bool(fh["data"][n].attrs["success"]) for n in by_name}
        kinds = {n: str(fh["data"][n].attrs["violation_kind"]) for n in by_name}
        seeds = {n: int(fh["data"][n].attrs["seed"]) for n in by_name}
    assert raw == ds.masks
    assert set(ds.masks) == {"success", "failed", "violation"}
    assert ds.masks["success"] == [n for n in by_name if success[n]]
    assert ds.masks["failed"] == [n for n in by_name if not success[n]]
    assert ds.masks["violation"] == [n for n in by_name if kinds[n]]
    assert ds.masks["success"] and ds.masks["failed"]  # the toy-risky ensemble does both
    assert ds.env_args["type"] == ROBOMIMIC_GYM_TYPE
    assert ds.env_args["config"]["state_columns"] == [list(c) for c in STATE_COLUMNS]
    cols, start = {}, 0
    for key, width in STATE_COLUMNS:
        cols[key] = slice(start, start + width)
        start += width
    for name, ep in by_name.items():
        assert ep.states is not None and ep.states.shape == (ep.length, STATE_DIM)
        st = ep.states
        assert np.all(st[:, cols["episode_seed"]] == seeds[name])
        np.testing.assert_array_equal(st[:, cols["step"]].ravel(), np.arange(ep.length))
        np.testing.assert_array_equal(st[:, cols["executed_action"]], ep.actions)
        np.testing.assert_allclose(st[:, cols["joint_pos"]], ep.obs[:, OBS_SLICES["joint_pos"]])
