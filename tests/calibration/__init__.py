"""Tests of `safechem_core.calibration`."""
