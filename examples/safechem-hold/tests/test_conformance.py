from safechem_hold.plugin import HoldBackup

from safechem_core.testing import ToyTaskEnv, check_backup_controller


def test_hold_backup_conforms():
    check_backup_controller(HoldBackup, lambda: ToyTaskEnv(n_envs=2, seed=0))
