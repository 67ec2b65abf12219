"""skylane.sim: Physics (PyBullet or vectorized numpy) and the episode clock."""
