"""Tests of `safechem_core.ensemble`."""
