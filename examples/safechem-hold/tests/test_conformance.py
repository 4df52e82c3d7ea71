from safechem_core.testing import ToyTaskEnv, check_backup_controller
from safechem_hold.plugin import HoldBackup


def test_hold_backup_conforms():
    check_backup_controller(HoldBackup, lambda: ToyTaskEnv(n_envs=2, seed=0))
