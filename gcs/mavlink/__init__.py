"""Sans-I/O MAVLink layer of the ground station.

- ``codec``: datagrams / byte streams -> typed messages (``messages``), counted skipping of bad
  input, and the encoders the ground side sends (heartbeat, setpoints, commands, stream requests);
- ``autopilots``: the ``AutopilotKind`` enum, ArduCopter and PX4 mode tables, MAV_CMD ids;
- ``profiles``: one ``AutopilotProfile`` class per firmware holding every quirk (modes, command
  params, launch order, setpoint timeout); mission actions -> COMMAND_LONG;
- ``commands``: ``CommandTracker``, acknowledged commands with timeouts and the one retry policy;
- ``streams``: ``StreamManager``, telemetry stream requests with fallback and re-requests;

Imports ``gcs.common``, ``mavwire`` (frame layout, CRC, frame iteration, signing bytes) and pymavlink;
nothing here opens a socket or reads a clock: callers pass bytes in, take bytes out, and hand
every state machine the current time.
"""
