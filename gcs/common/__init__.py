"""The floor every other package stands on: the error tree (``errors``), the geodetic
projection of the mission frame (``geo``) and the firmware-neutral actions the mission asks of a
vehicle and the MAVLink layer translates (``actions``). Pure: imports only the standard library
and numpy, and nothing else of ``gcs``."""
