"""Tests of `safechem_core.cli`."""
