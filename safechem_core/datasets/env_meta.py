"""robomimic's environment metadata (``data.attrs["env_args"]``) for the SDK's files.

robomimic reads ``env_args`` as JSON with three keys and builds the environment from them
(robomimic/utils/file_utils.py ``get_env_metadata_from_dataset``; robomimic/utils/env_utils.py
``create_env_from_metadata`` -> ``create_env(env_type, env_name, **env_kwargs)``):

* ``env_name`` (str): the name the env class is built from; for the gym type,
  ``gym.make(env_name, **env_kwargs)`` (robomimic/envs/env_gym.py).
* ``type`` (int): a value of ``robomimic.envs.env_base.EnvType``: 1 robosuite, 2 gym,
  3 iGibson MOMART.
* ``env_kwargs`` (dict): keyword arguments of the env's constructor.

The SDK's environments are Gymnasium environments (`safechem_core.gym`), so its files name the
gym type and the registered id (``safechem/Lift-v0``) with ``env_kwargs = {"sim": <simulator>,
**simulator config}``, which is what ``gymnasium.make`` takes. The SDK's own keys
(``simulator``, ``task``, ``config``, ``replay``, ...) stay beside them. Files written before
this (``type`` the simulator name or ``"safechem"``, no ``env_kwargs``) still read; their
metadata is normalised the same way by `robomimic_env_meta`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ..errors import DatasetError

#: robomimic's ``EnvType`` values (robomimic/envs/env_base.py, class EnvType)
ROBOMIMIC_ENV_TYPES: dict[int, str] = {1: "robosuite", 2: "gym", 3: "ig_momart"}
#: ``EnvType.GYM_TYPE``: the SDK's environments are registered Gymnasium ids
ROBOMIMIC_GYM_TYPE = 2


def gym_env_id(task: str) -> str:
    """The Gymnasium id registered for `task` (`safechem_core.gym.ENV_IDS`):
    ``"pick_place"`` -> ``"safechem/PickPlace-v0"``."""
    return "safechem/" + "".join(part.capitalize() for part in task.split("_")) + "-v0"


def _valid_type(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value in ROBOMIMIC_ENV_TYPES


def _sim_config(env_args: Mapping[str, Any]) -> dict[str, Any]:
    """The simulator config a writer recorded: ``env_kwargs`` (rollouts) or
    ``config.sim_config`` (demos)."""
    kwargs = env_args.get("env_kwargs")
    if isinstance(kwargs, Mapping):
        return dict(kwargs)
    config = env_args.get("config")
    if isinstance(config, Mapping) and isinstance(config.get("sim_config"), Mapping):
        return dict(config["sim_config"])
    return {}


def robomimic_env_meta(env_args: Mapping[str, Any]) -> dict[str, Any]:
    """`env_args` with robomimic's ``env_name`` / ``type`` / ``env_kwargs`` made valid.

    A file of the SDK (``simulator`` and ``task`` given) names its Gymnasium id and the gym
    type, ``env_kwargs`` holding ``sim`` and the simulator config; a ``type`` that is already
    one of robomimic's values is kept (a converted robosuite dataset stays robosuite). Other
    mappings keep valid values and get defaults for missing ones. Every other key is kept.

    Raises:
        DatasetError: ``env_kwargs`` is present but not a mapping, or ``env_name`` not a string.
    """
    out = dict(env_args)
    kwargs = out.get("env_kwargs")
    if kwargs is not None and not isinstance(kwargs, Mapping):
        raise DatasetError(
            f"env_args['env_kwargs'] = {kwargs!r:.80} is not a mapping; robomimic passes it as "
            "keyword arguments to the env's constructor. Fix: store a dict (or leave it out)."
        )
    name = out.get("env_name")
    if name is not None and not isinstance(name, str):
        raise DatasetError(
            f"env_args['env_name'] = {name!r:.80} is not a string. Fix: store the env's name "
            "(for the SDK's files the Gymnasium id, e.g. 'safechem/Lift-v0')."
        )
    task, simulator = out.get("task"), out.get("simulator")
    ours = isinstance(task, str) and isinstance(simulator, str)
    if ours and not _valid_type(out.get("type")):
        out["type"] = ROBOMIMIC_GYM_TYPE
        out["env_name"] = gym_env_id(str(task))
        out["env_kwargs"] = {"sim": simulator, **_sim_config(out)}
        return out
    if not _valid_type(out.get("type")):
        out["type"] = ROBOMIMIC_GYM_TYPE
    if not isinstance(out.get("env_name"), str):
        out["env_name"] = gym_env_id(task) if isinstance(task, str) else "unknown"
    out["env_kwargs"] = dict(kwargs) if isinstance(kwargs, Mapping) else {}
    return out
