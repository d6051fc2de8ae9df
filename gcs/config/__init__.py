"""The mission config: frozen dataclasses (``schema``), the field checks and the one
connection-string grammar (``checks``), and ``load_config`` (``loader``), which reads every file
a mission names and validates everything before anything flies. Imports ``gcs.common``,
``gcs.control``, ``gcs.battery`` and ``gcs.mavlink.signing`` (to build what the files hold);
nothing above it. The loader is the only module here that reads files (yaml)."""
