"""Tests of `safechem_core.gym` and the Gymnasium view."""
