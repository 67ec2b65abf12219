"""The sim's compiled (numba) per-tick kernels, one module per concern; each is the only implementation of
its law in production (the numpy references they are tested against live in ``tests/sim/sim_reference.py``).

* :mod:`.physics` — the rotor wrench, the semi-implicit Euler tick, PyBullet's state read-back, Euler angles;
* :mod:`.pairs` — neighbour search over a uniform grid of radius-sized cells (pairs within a radius);
* :mod:`.safety` — the per-tick safety flags (no-fly, airspace, ground, target, contact);
* :mod:`.observation` — the noisy readings and neighbour differences of the observations;
* :mod:`.rewards` — the reward vectors after the progress factor.

A kernel calls only functions of its own module: ``cache=True`` notices edits to the defining file only.
"""
