"""Tests of the MuJoCo plugin, `plugins/safechem_mujoco`."""
