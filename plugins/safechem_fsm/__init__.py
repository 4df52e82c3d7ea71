"""FSM backup controller and scripted demonstrator for the lab tasks (CasADi IK).

Importing this package imports neither casadi nor a simulator; `safechem_fsm.fsm` and
`safechem_fsm.ik` import casadi when an IK solver is first built.
"""

from __future__ import annotations

from .config import FsmConfig, FsmDemoConfig

__all__ = ["FsmConfig", "FsmDemoConfig"]
