"""robomimic parses the SDK's ``env_args`` and names its environment.

With robomimic importable (``robomimic.utils.env_utils`` needs only termcolor and tqdm), its own
functions are called; otherwise the tests do what robomimic's code does, cited line by line
from robomimic 0.3.0 (robomimic/utils/file_utils.py ``get_env_metadata_from_dataset``,
robomimic/utils/env_utils.py ``get_env_type`` / ``create_env_from_metadata``,
robomimic/envs/env_base.py ``EnvType``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from safechem_core.datasets import (
    ROBOMIMIC_ENV_TYPES,
    Episode,
    gym_env_id,
    read_robomimic,
    robomimic_env_meta,
    write_robomimic,
)
from safechem_core.errors import DatasetError


def _file(tmp_path: Path, env_args: dict[str, Any]) -> Path:
    eps = [Episode("demo_0", np.zeros((3, 29)), np.zeros((3, 8)))]
    return write_robomimic(tmp_path / "d.hdf5", eps, env_args)


def _demos_env_args() -> dict[str, Any]:
    """What `safechem_core.demos.collect_demos` passes (``type`` the simulator's name)."""
    return {
        "simulator": "mujoco",
        "task": "pick_place",
        "env_name": "pick_place",
        "type": "mujoco",
        "config": {"sim_config": {"max_episode_steps": 300}, "policy": "fsm-demo", "seed": 0},
        "replay": {"demo_0": {"episode_seed": 7}},
    }


def _get_env_metadata_from_dataset(path: Path) -> dict[str, Any]:
    # robomimic/utils/file_utils.py get_env_metadata_from_dataset: json.loads of the attr
    with h5py.File(path, "r") as f:
        return json.loads(f["data"].attrs["env_args"])


def _robomimic_parse(env_meta: dict[str, Any]) -> tuple[int, str, dict[str, Any]]:
    """robomimic/utils/env_utils.py create_env_from_metadata up to the env class's constructor:
    ``env_name = env_meta["env_name"]``, ``env_type = env_meta["type"]`` (get_env_type),
    ``env_kwargs = env_meta["env_kwargs"]``; get_env_class compares env_type with the EnvType
    ints (any other value reaches ``raise Exception("code should never reach this point")``);
    create_env passes ``env_name, render, render_offscreen, use_image_obs,
    postprocess_visual_obs`` and ``**env_kwargs`` to the class."""
    env_name, env_type, env_kwargs = env_meta["env_name"], env_meta["type"], env_meta["env_kwargs"]
    assert env_type in ROBOMIMIC_ENV_TYPES, env_type
    assert isinstance(env_name, str) and isinstance(env_kwargs, dict)
    reserved = {"env_name", "render", "render_offscreen", "use_image_obs", "postprocess_visual_obs"}
    assert not reserved & set(env_kwargs), "env_kwargs would collide with create_env's arguments"
    return env_type, env_name, env_kwargs


def test_demos_env_args_parse_as_robomimic_does(tmp_path: Path) -> None:
    meta = _get_env_metadata_from_dataset(_file(tmp_path, _demos_env_args()))
    env_type, env_name, env_kwargs = _robomimic_parse(meta)
    assert (env_type, env_name) == (2, "safechem/PickPlace-v0")  # EnvType.GYM_TYPE
    assert env_kwargs == {"sim": "mujoco", "max_episode_steps": 300}
    # the SDK's own keys stay readable by its reader
    ds = read_robomimic(tmp_path / "d.hdf5")
    assert ds.env_args["simulator"] == "mujoco" and ds.env_args["task"] == "pick_place"
    assert ds.env_args["config"]["policy"] == "fsm-demo"
    assert ds.env_args["replay"]["demo_0"]["episode_seed"] == 7


def test_old_files_still_read_and_normalise(tmp_path: Path) -> None:
    path = tmp_path / "old.hdf5"
    _file(tmp_path, {})
    (tmp_path / "d.hdf5").rename(path)
    with h5py.File(path, "a") as fh:  # as written before: type a string, no env_kwargs
        fh["data"].attrs["env_args"] = json.dumps(
            {"simulator": "toy", "task": "toy", "type": "safechem", "env_name": "toy"}
        )
    ds = read_robomimic(path)
    assert ds.env_args["type"] == "safechem"  # read as stored
    assert _robomimic_parse(ds.env_meta) == (2, "safechem/Toy-v0", {"sim": "toy"})


def test_foreign_metadata_is_kept() -> None:
    robosuite = {"env_name": "Lift", "type": 1, "env_kwargs": {"robots": ["Panda"]}}
    assert robomimic_env_meta(robosuite) == robosuite
    assert robomimic_env_meta({}) == {"env_name": "unknown", "type": 2, "env_kwargs": {}}


def test_bad_metadata_named(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match=r"env_kwargs.*not a mapping.*Fix"):
        _file(tmp_path, {"env_kwargs": [1, 2]})
    with pytest.raises(DatasetError, match=r"env_name.*not a string"):
        robomimic_env_meta({"env_name": 3})


def test_gym_ids_match_the_registered_ones() -> None:
    pytest.importorskip("gymnasium")
    from safechem_core.gym import ENV_IDS

    for env_id, (task, _) in ENV_IDS.items():
        assert gym_env_id(task) == env_id


def _robomimic_env_utils() -> Any:
    try:
        import robomimic.envs.env_base as env_base
        import robomimic.utils.env_utils as env_utils
    except ImportError:
        pytest.skip("robomimic is not installed (its parse is reimplemented in the tests above)")
    return env_utils, env_base


def test_robomimic_itself_parses_and_builds(tmp_path: Path, monkeypatch: Any) -> None:
    env_utils, env_base = _robomimic_env_utils()
    gymnasium = pytest.importorskip("gymnasium")
    import safechem_core.gym  # noqa: F401  (registers the ids)

    meta = _get_env_metadata_from_dataset(_file(tmp_path, {"simulator": "toy", "task": "toy"}))
    assert env_utils.get_env_type(env_meta=meta) == env_base.EnvType.GYM_TYPE
    # robomimic's EnvGym imports the pre-Gymnasium ``gym``; Gymnasium's make has its signature
    monkeypatch.setitem(sys.modules, "gym", gymnasium)
    monkeypatch.setitem(sys.modules, "d4rl", None)
    env = env_utils.create_env_from_metadata(env_meta=meta)
    assert env.name == "safechem/Toy-v0"
    assert env.env.action_space.shape == (8,)
    env.env.close()
