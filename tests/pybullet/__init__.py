"""Tests of the PyBullet plugin, `plugins/safechem_pybullet`."""
