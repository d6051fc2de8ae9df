"""The mission config, resolved: frozen dataclasses (``schema``) that carry the built objects the
rest of the station uses (``cfg.region.shape``, ``cfg.density.phi``,
``cfg.vehicles[i].voltage_model``, ``cfg.link.signing.key``), the field checks (``checks``), the
one connection-string grammar shared with the link (``connection``), and ``load_config``
(``loader``), which validates everything before anything flies and reads every file a mission
names exactly once (through ``files``: regular files only, size-limited). Imports
``gcs.common``, ``gcs.control``, ``gcs.battery`` and ``gcs.mavlink.signing`` (to build what the
files hold); nothing above it. Only ``loader`` and ``files`` touch the file system."""
