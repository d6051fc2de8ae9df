"""Time one full control step (partition + centroids + Jacobians + S + law) of ``gcs.control``.

N = 7, 32, 100, 500 generators at seeded random positions in a 100 m x 100 m square, uniform
density and 0.01 + four Gaussians; median of ``--repeats`` steps (>= 20), timed in 5 rounds of
consecutive steps per case (warm caches, as in a control loop; a noisy machine's slow spells
then weigh on every case alike). Prints a table and, as the last line, one JSON object
``{"uniform": {"7": ms, ...}, "gaussian": {...}}``.

Where the C++/CGAL package ``coverage-control`` is importable, its plain Lloyd step is timed on the
same positions in the same process and the ratio is printed; otherwise that column is skipped.

Usage: ``.venv/bin/python benchmarks/controller.py [--repeats 60] [--seed 7] [--clock wall|cpu]``
"""

from __future__ import annotations

import argparse
import importlib
import importlib.machinery
import importlib.util
import json
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from gcs.control import (
    ControlInputs,
    ControlParams,
    ConvexRegion,
    GaussianMixtureDensity,
    UniformDensity,
    compute_step,
)
from gcs.control.density import Density

SIZES = (7, 32, 100, 500)
SIDE_M = 100.0
GAUSSIAN = GaussianMixtureDensity(
    centres_ned_m=[(25.0, 30.0), (70.0, 75.0), (60.0, 20.0), (30.0, 80.0)],
    sigmas_m=[8.0, 12.0, 10.0, 15.0],
    weights=[1.0, 0.8, 0.6, 0.5],
    floor=0.01,
)


def make_inputs(n: int, density: Density, rng: np.random.Generator) -> ControlInputs:
    """A team of n covering vehicles at random positions in the square, voltages falling."""
    region = ConvexRegion([[0.0, 0.0], [SIDE_M, 0.0], [SIDE_M, SIDE_M], [0.0, SIDE_M]])
    positions = rng.uniform(0.0, SIDE_M, size=(n, 2))
    access = np.stack([np.zeros(n), rng.uniform(0.0, SIDE_M, size=n)], axis=1)
    return ControlInputs(
        positions_ned_m=positions,
        voltages_v=rng.uniform(10.8, 12.4, size=n),
        voltage_slopes_v_s=np.full(n, -1.5e-3),
        access_points_ned_m=access,
        covering=np.ones(n, dtype=bool),
        docking=np.zeros(n, dtype=bool),
        v_crit_v=np.full(n, 10.0),
        speed_limit_m_s=np.full(n, 5.0),
        region=region,
        density=density,
    )


def interleaved_medians_ms(
    fns: list[Callable[[], Any]], repeats: int, clock: Callable[[], float] = time.perf_counter,
    rounds: int = 5,
) -> list[float]:
    """Median time in ms of each fn over ``repeats`` calls, taken in ``rounds`` rounds.

    Each round times a block of consecutive calls of every fn in turn (after 2 untimed calls, so
    its caches are warm as in a control loop); spreading the blocks over the whole run makes a
    slow spell of a shared machine weigh on every case alike.
    """
    block = max(1, -(-repeats // rounds))
    times: list[list[float]] = [[] for _ in fns]
    for _ in range(rounds):
        for fn, out in zip(fns, times):
            fn()
            fn()
            for _ in range(block):
                t0 = clock()
                fn()
                out.append((clock() - t0) * 1e3)
    return [statistics.median(t) for t in times]


def load_coverage_control() -> Any | None:
    """``coverage_control``'s compiled core, or None if the package is not installed.

    The package's ``__init__`` imports torch (for its learning tools); the CGAL core it wraps
    does not need it, so when that import fails the extension module is loaded from its file.
    """
    spec = importlib.util.find_spec("coverage_control")
    if spec is None:
        return None
    try:
        return importlib.import_module("coverage_control")
    except ImportError:
        pass
    for folder in spec.submodule_search_locations or []:
        for path in sorted(Path(folder).glob("_core*.so")):
            loader = importlib.machinery.ExtensionFileLoader("coverage_control._core", str(path))
            core_spec = importlib.util.spec_from_file_location("coverage_control._core", path, loader=loader)
            if core_spec is None:
                continue
            module = importlib.util.module_from_spec(core_spec)
            loader.exec_module(module)
            return module
    return None


def coverage_control_timer(positions: np.ndarray, density_kind: str) -> Callable[[], Any] | None:
    """A plain Lloyd step of the ``coverage-control`` package on these positions, if importable.

    Its world is ``pWorldMapSize`` (default 1024) units square: positions and Gaussians are scaled
    from the 100 m square. Returns None if the package is missing.
    """
    cc = load_coverage_control()
    if cc is None:
        return None
    params = cc.Parameters()
    scale = float(params.pWorldMapSize) / SIDE_M
    n = len(positions)
    pts = cc.PointVector()
    for p in positions:
        pts.append(cc.Point2(float(p[1]) * scale, float(p[0]) * scale))
    world = cc.WorldIDF(params)
    if density_kind == "gaussian":
        for (cn, ce), s, w in zip(GAUSSIAN.centres_ned_m, GAUSSIAN.sigmas_m, GAUSSIAN.weights):
            world.AddNormalDistribution(
                cc.BivariateNormalDistribution(cc.Point2(ce * scale, cn * scale), s * scale, w)
            )
    env = cc.CoverageSystem(params, world, pts)

    def step() -> None:
        env.ComputeVoronoiCells()
        cells = env.GetVoronoiCells()
        actions = cc.PointVector()
        for i in range(n):
            actions.append(cells[i].centroid - env.GetRobotPosition(i))
        env.StepActions(actions)

    return step


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=60, help="timed steps per case (>= 20), in 5 rounds")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument(
        "--clock",
        choices=("wall", "cpu"),
        default="wall",
        help="wall time (default) or this process's CPU time (steadier on a loaded machine)",
    )
    args = ap.parse_args(argv)
    clock = time.perf_counter if args.clock == "wall" else time.process_time
    repeats = max(20, args.repeats)
    params = ControlParams(law="paper", eps=1e-3)
    results: dict[str, dict[str, float]] = {"uniform": {}, "gaussian": {}}
    have_cc = load_coverage_control() is not None
    header = f"{'density':<9} {'N':>5} {'gcs ms':>9}"
    header += f" {'cov-ctrl ms':>12} {'ratio':>7}" if have_cc else ""
    print(header)
    cases = []
    for kind, density in (("uniform", UniformDensity()), ("gaussian", GAUSSIAN)):
        for n in SIZES:
            inputs = make_inputs(n, density, np.random.default_rng(args.seed + n))
            cases.append((kind, n, inputs))
    def stepper(inputs: ControlInputs) -> Callable[[], Any]:
        return lambda: compute_step(inputs, params)

    ours = interleaved_medians_ms([stepper(inputs) for _, _, inputs in cases], repeats, clock)
    theirs: list[float | str | None] = [None] * len(cases)
    if have_cc:
        timers: list[Callable[[], Any]] = []
        slots: list[int] = []
        for k, (kind, _, inputs) in enumerate(cases):
            try:
                timer = coverage_control_timer(np.asarray(inputs.positions_ned_m), kind)
            except Exception as exc:  # an API we could not drive: say so, keep our column
                theirs[k] = f"(coverage-control failed: {type(exc).__name__}: {exc})"
                continue
            if timer is not None:
                timers.append(timer)
                slots.append(k)
        for k, cc_ms in zip(slots, interleaved_medians_ms(timers, repeats, clock)):
            theirs[k] = cc_ms
    for (kind, n, _), ms, cc in zip(cases, ours, theirs):
        results[kind][str(n)] = round(ms, 4)
        line = f"{kind:<9} {n:>5} {ms:>9.3f}"
        if isinstance(cc, float):
            line += f" {cc:>12.3f} {cc / ms:>7.1f}"
        elif isinstance(cc, str):
            line += f"  {cc}"
        print(line)
    if not have_cc:
        print("coverage-control is not importable: skipped the comparison column")
    print(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
