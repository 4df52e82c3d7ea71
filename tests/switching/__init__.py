"""Tests of `safechem_core.switching`."""
