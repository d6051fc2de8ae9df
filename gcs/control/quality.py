"""Coverage quality CQ (paper eq 25): area(union_i (S_i ∩ Q)) / area(Q) for disc footprints.

Exact up to rounding: the area of (union of discs) ∩ Q is the Green's-theorem boundary integral
(1/2) ∮ (x dy - y dx) over its boundary, which consists of

* arcs of each circle that lie in Q and in no other disc, and
* pieces of Q's edges that lie in at least one disc.

Both are found as unions of parameter intervals (angles on a circle, fractions of an edge), in
closed form; no polygon approximation of the discs is involved.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.common.errors import GeometryError
from gcs.control.region import ConvexRegion

FloatArray = NDArray[np.float64]
TWO_PI = 2.0 * math.pi


def _merge(intervals: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Union of closed intervals as sorted disjoint intervals."""
    out: list[tuple[float, float]] = []
    for lo, hi in sorted(intervals):
        if out and lo <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], hi))
        else:
            out.append((lo, hi))
    return out


def _add_arc(bucket: list[tuple[float, float]], centre: float, half_width: float) -> None:
    """Add the angular interval centre +- half_width to ``bucket`` as pieces within [0, 2 pi]."""
    if half_width >= math.pi:
        bucket.append((0.0, TWO_PI))
        return
    lo = (centre - half_width) % TWO_PI
    hi = lo + 2.0 * half_width
    if hi <= TWO_PI:
        bucket.append((lo, hi))
    else:
        bucket.append((lo, TWO_PI))
        bucket.append((0.0, hi - TWO_PI))


def union_disc_area_in_region_m2(
    centres_ned_m: ArrayLike, radius_m: float, region: ConvexRegion
) -> float:
    """Area (m^2) of (union of discs of radius ``radius_m`` at centres (N, 2)) ∩ Q."""
    c = np.asarray(centres_ned_m, dtype=np.float64).reshape(-1, 2)
    if not math.isfinite(radius_m) or radius_m < 0.0:
        raise GeometryError(f"sensor radius must be finite and >= 0, got {radius_m}")
    if not np.all(np.isfinite(c)):
        raise GeometryError("footprint centres must be finite")
    r = float(radius_m)
    if len(c) == 0 or r == 0.0:
        return 0.0
    # identical discs: keep the first (otherwise each hides the other's whole boundary)
    tol = 1e-12 * max(r, region.diameter_m)
    gaps = np.hypot(c[:, None, 0] - c[None, :, 0], c[:, None, 1] - c[None, :, 1])
    keep = ~np.triu(gaps <= tol, 1).any(axis=0)  # drop a disc equal to an earlier one
    origin = region.centroid_ned_m  # integrate about Q's centroid: less cancellation
    c = c[keep] - origin
    normals = region.normals
    offsets = region.offsets_m - normals @ origin
    total = 0.0
    # ---- arcs
    for i in range(len(c)):
        excluded: list[tuple[float, float]] = []
        delta = c - c[i]
        dist = np.hypot(delta[:, 0], delta[:, 1])
        for j in np.nonzero((dist < 2.0 * r) & (np.arange(len(c)) != i))[0]:
            _add_arc(excluded, math.atan2(delta[j, 1], delta[j, 0]), math.acos(dist[j] / (2.0 * r)))
        slack = (offsets - normals @ c[i]) / r  # outside edge k where cos(theta - psi_k) > slack_k
        for k in np.nonzero(slack < 1.0)[0]:
            psi = math.atan2(normals[k, 1], normals[k, 0])
            _add_arc(excluded, psi, math.pi if slack[k] <= -1.0 else math.acos(slack[k]))
        merged = _merge(excluded)
        kept: list[tuple[float, float]] = []
        start = 0.0
        for lo, hi in merged:
            if lo > start:
                kept.append((start, lo))
            start = max(start, hi)
        if start < TWO_PI:
            kept.append((start, TWO_PI))
        cx, cy = c[i]
        for t1, t2 in kept:
            total += 0.5 * (
                r * cx * (math.sin(t2) - math.sin(t1))
                - r * cy * (math.cos(t2) - math.cos(t1))
                + r * r * (t2 - t1)
            )
    # ---- pieces of Q's edges inside some disc
    for a, b in region.edges - origin:
        d = b - a
        dd = float(d @ d)
        inside: list[tuple[float, float]] = []
        for cj in c:
            f = a - cj
            half_b = float(f @ d)
            disc = half_b * half_b - dd * (float(f @ f) - r * r)
            if disc <= 0.0:
                continue
            sq = math.sqrt(disc)
            t1 = max((-half_b - sq) / dd, 0.0)
            t2 = min((-half_b + sq) / dd, 1.0)
            if t2 > t1:
                inside.append((t1, t2))
        for t1, t2 in _merge(inside):
            p1 = a + t1 * d
            p2 = a + t2 * d
            total += 0.5 * float(p1[0] * p2[1] - p1[1] * p2[0])
    return max(total, 0.0)


def coverage_quality(centres_ned_m: ArrayLike, radius_m: float, region: ConvexRegion) -> float:
    """CQ (eq 25) in [0, 1]: covered fraction of Q by discs of ``radius_m`` at centres (N, 2)."""
    return min(1.0, union_disc_area_in_region_m2(centres_ned_m, radius_m, region) / region.area_m2)
