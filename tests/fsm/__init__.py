"""Tests of the FSM plugin, `plugins/safechem_fsm`."""
