"""The floor every other package stands on: the error tree (``errors``) and the geodetic
projection of the mission frame (``geo``). Pure: imports only the standard library and numpy,
and nothing else of ``gcs``."""
