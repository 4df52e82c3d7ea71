"""MuJoCo simulator plugin of safechem-shield.

`safechem_mujoco.robot` builds the FP3 robot into a `mujoco.MjSpec` from the robot description.
Importing this package does not import mujoco; the modules that need it import it when used.
"""

from __future__ import annotations
