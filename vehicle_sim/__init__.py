"""A pure-Python MAVLink quadrotor simulator with a LiPo battery model (ArduCopter and PX4 personalities).

``SimVehicle`` is the sans-I/O vehicle (bytes and time in, bytes out); ``vehicle_sim.runner`` runs
fleets of them over UDP or in lockstep on a virtual clock.
"""

from vehicle_sim.params import BatteryParams, DynamicsParams, VehicleParams
from vehicle_sim.vehicle import SimVehicle

__version__ = "0.1.0"
__all__ = ["BatteryParams", "DynamicsParams", "SimVehicle", "VehicleParams", "__version__"]
