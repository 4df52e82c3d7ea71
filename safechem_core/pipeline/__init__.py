"""The SAFE-CHEM pipeline: rollouts, calibration grid, shielded sweep, comparison, report."""
