"""Tests of `safechem_core.toy`."""
