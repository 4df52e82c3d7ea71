"""Tests of `safechem_core.metrics`."""
