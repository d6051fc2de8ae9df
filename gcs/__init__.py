"""Ground-control service for persistent, energy-aware coverage with docking over MAVLink."""

__version__ = "0.1.0"
