"""control/: the simulated two-Panda testbed.

MuJoCo scene loading, Cartesian impedance controllers, the momentum force observer, the
simulated patient and therapist, desired motions and the 1 kHz episode runner.

This package never imports policy/, web/ or server/. Importing ``control`` itself does not
import mujoco, so the pure data modules (``control.tasks``, ``control.record``,
``control.config``) stay usable by web/ without a physics dependency.
"""
