"""The edge: where sockets, files, clocks and asyncio live. ``service`` runs a ``GroundStation``
in one asyncio event loop over the transports of ``link`` (UDP, TCP, serial) on the clock of
``clock`` (real, scaled); ``outputs`` writes the run folder (events, metrics, tlog), ``journal``
the restart journal, ``status`` renders the live view. Imports ``gcs.station`` and below."""
