"""Tests of `safechem_core.policies`."""
