"""Registers the ``pybullet`` simulator (entry point ``safechem: pybullet``); no pybullet import."""

from __future__ import annotations

from safechem_core.hookspecs import RegisterFn, hookimpl

from .config import PybulletConfig


@hookimpl
def safechem_register(register: RegisterFn) -> None:
    register(
        kind="simulator",
        name="pybullet",
        factory="safechem_pybullet.env:PybulletTaskEnv",
        config=PybulletConfig,
        description="PyBullet FP3 + the lab tasks (lift, pick_place, insertion); a DIRECT "
        "client per env, TinyRenderer frames",
        hint="pip install 'safechem-shield[pybullet]'",
    )
