"""Tests of `safechem_core.bridge`."""
