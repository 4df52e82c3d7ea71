"""Tests of `safechem_core.robot`."""
