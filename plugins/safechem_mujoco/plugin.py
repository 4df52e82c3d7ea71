"""Registers the ``mujoco`` simulator (entry point ``safechem: mujoco``); imports no mujoco."""

from __future__ import annotations

from safechem_core.hookspecs import RegisterFn, hookimpl

from .config import MujocoConfig


@hookimpl
def safechem_register(register: RegisterFn) -> None:
    register(
        kind="simulator",
        name="mujoco",
        factory="safechem_mujoco.env:MujocoTaskEnv",
        config=MujocoConfig,
        description="MuJoCo FP3 + the lab tasks (lift, pick_place, insertion); n_envs MjData",
        hint="pip install 'safechem-shield[mujoco]'",
    )
