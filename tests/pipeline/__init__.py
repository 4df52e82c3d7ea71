"""Tests of `safechem_core.pipeline`."""
