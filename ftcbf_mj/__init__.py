"""ftcbf-mj: distributed robust fixed-time CBF control for robot fleets on MuJoCo."""

__version__ = "0.1.0"
