"""The test suite, a package tree that mirrors the packages it tests.

`tests/<name>/` tests `safechem_core/<name>/` (`tests/core/` the modules at the top of
`safechem_core`); `tests/mujoco`, `tests/pybullet` and `tests/fsm` test the plugins in
`plugins/safechem_<name>/`; `tests/parity` compares the two engines and `tests/reliability`
feeds faults through the whole stack. Every folder is a package, so helpers are imported by
their full name (`from tests.ensemble.ensemble_helpers import random_checkpoint`) and two test
files may share a basename.
"""
