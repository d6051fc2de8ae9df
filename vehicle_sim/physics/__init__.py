"""PURE: the simulated airframe and its pack, stepped by the caller's dt_s.

`dynamics` steps a translational multirotor in local NED (`step(state, command, dt_s, params, rng)`);
`battery` steps the Tremblay-Dessaint LiPo pack (`step(state, power_w, dt_s, params)`). Floats and
frozen dataclasses in and out, inputs never mutated. This package imports the standard library's
math, random, dataclasses and enum and `vehicle_sim.params`, nothing else: no MAVLink, no pymavlink,
no sockets, no asyncio, no clocks (tests/test_layers.py checks it).
"""
