"""Tests of the conformance kit, `safechem_core.testing`."""
