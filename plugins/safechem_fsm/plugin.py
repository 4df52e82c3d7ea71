"""Registers the FSM backup (``fsm``) and the scripted demonstrator (``fsm-demo``)."""

from __future__ import annotations

from safechem_core.hookspecs import RegisterFn, hookimpl

from .config import FsmConfig, FsmDemoConfig

_HINT = "pip install 'safechem-shield[fsm]'"


@hookimpl
def safechem_register(register: RegisterFn) -> None:
    register(
        kind="backup",
        name="fsm",
        factory="safechem_fsm.fsm:FsmController.from_config",
        config=FsmConfig,
        description="per-task finite-state machine with CasADi IK; infers its phase at takeover",
        hint=_HINT,
    )
    register(
        kind="backup",
        name="fsm-demo",
        factory="safechem_fsm.demonstrator:FsmDemonstrator.from_config",
        config=FsmDemoConfig,
        description="scripted demonstrator: the FSM's phases, faster, with human-like variation",
        hint=_HINT,
    )
