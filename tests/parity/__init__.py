"""The two engines, MuJoCo and PyBullet, compared."""
