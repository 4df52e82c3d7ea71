"""Tests of `safechem_core.tasks`."""
