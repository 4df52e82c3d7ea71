"""Tests of `safechem_core.datasets`."""
