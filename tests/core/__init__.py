"""Tests of the modules at the top of `safechem_core`: shield, envelope, plugins, schemas."""
