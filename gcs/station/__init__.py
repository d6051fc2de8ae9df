"""The ground station, sans-I/O: ``GroundStation`` (``ground_station``) wires the MAVLink layer,
the per-vehicle telemetry records (``fleet``: typed state with ages, the snapshot the tick
reads), the mission machine and the control core; ``invariants`` checks every tick and every
outgoing datagram. Bytes and time in, bytes, events and metrics out. Imports every pure layer
(``common``, ``control``, ``battery``, ``config``, ``mavlink``, ``mission``) and ``mavwire``; never sockets,
files, clocks or asyncio."""
