"""A pure-Python MAVLink quadrotor simulator with a LiPo battery model (ArduCopter and PX4 personalities)."""

__version__ = "0.1.0"
