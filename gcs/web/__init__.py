"""The mission in the browser: a live map of the mission with the operator's controls, and the replay
of a run. ``scene`` and ``view_model`` build the page's data from a mission config and a
``GroundStation`` (pure: no sockets, files or clocks); ``history`` keeps the charts' rows and the
events feed; ``live`` serves a running station's frames, ``replay`` a run folder's (its metrics
and events turned into the same frames); ``hub`` coalesces frames to the connected pages (one in
flight per page, drop to latest); ``server`` is the aiohttp app in the service's own asyncio loop;
``static/`` the page (plain HTML, JS and CSS: no build step, no CDN). Imports ``gcs.edge`` and
every layer below it; nothing imports it but ``gcs.cli``."""
