"""A pure-Python MAVLink quadrotor simulator with a LiPo battery model (ArduCopter and PX4 personalities).

``SimVehicle`` is the sans-I/O vehicle (bytes and time in, bytes out); ``vehicle_sim.runner`` runs
fleets of them over UDP or in lockstep on a virtual clock.

Layout, bottom up: ``physics/`` (airframe dynamics and the pack: pure), ``autopilot/`` (what the
firmware decides: personality tables, the mode/arm machine, failsafes, fences, the mission
protocol, command handlers), ``telemetry`` (what the vehicle streams), ``vehicle`` (``SimVehicle``,
the join), ``fleet`` (``FleetStepper``: vehicles and their fault channels, sans-I/O), ``runner`` and
``clock`` (sockets, clocks, pacing: the only I/O), ``__main__`` (the ``vehicle-sim`` CLI). Beside
them: ``params``, ``fleet_config`` (the fleet YAML), ``faults``, ``protocol`` (MAVLink tables),
``mavframe`` / ``mavdecode`` / ``signing`` (the wire), ``geo``, ``driver`` (a test ground station).

``compiled`` decides at import whether the hot modules run compiled (mypyc) or from source.
"""

from vehicle_sim import compiled

compiled.activate()  # before any compiled module is imported

from vehicle_sim.params import BatteryParams, DynamicsParams, VehicleParams  # noqa: E402
from vehicle_sim.vehicle import SimVehicle  # noqa: E402

if compiled.ACTIVE:
    compiled.import_all()  # all of them while the build just checked is there (a rebuild renames it)

__version__ = "0.1.0"
__all__ = ["BatteryParams", "DynamicsParams", "SimVehicle", "VehicleParams", "__version__"]
