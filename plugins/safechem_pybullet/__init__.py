"""PyBullet simulator plugin of safechem-shield.

`safechem_pybullet.urdf` writes the FP3 robot as URDF from the robot description;
`safechem_pybullet.robot` loads it into a PyBullet client (DIRECT mode) and drives it.
Importing this package does not import pybullet.
"""

from __future__ import annotations
