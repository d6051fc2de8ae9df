"""Clipped Voronoi cells of generators in the convex region Q, as padded arrays (all cells at once).

Three exact methods with the same outputs: plain-Python Sutherland-Hodgman clipping of Q by every
other generator's bisector (up to ``_SCALAR_MAX`` generators without coincident pairs, where numpy's
per-call overhead would dominate; a fast path, off with ``gcs.common.fastpaths``), vertex
enumeration over each cell's candidate constraints (a fixed number of array operations; up to
``_ENUMERATE_MAX``) and sequential vectorised Sutherland-Hodgman clipping of Q by each candidate
bisector (above that). Candidates are Delaunay neighbours (all pairs for small sets; consecutive
points for collinear sets). The three round differently: their corners agree to ~1e-13 m in a
5 m region, not bit for bit. The weak inequality of the paper is kept: a point on a bisector
belongs to both cells.

Each polygon edge carries a label: the index ``j >= 0`` of the neighbour whose bisector it lies on,
``BOUNDARY`` for an edge of Q, or ``SPLIT`` for a split line between coincident generators.
The degenerate-input rules are described in ``gcs.control.partition``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import Delaunay, QhullError, cKDTree

from gcs.common import fastpaths
from gcs.control.region import ConvexRegion

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

BOUNDARY = -1
SPLIT = -2
_ALL_PAIRS_MAX = 10
_SCALAR_MAX = 12
_ENUMERATE_MAX = 40
_COINCIDENT_REL = 1e-10


# --------------------------------------------------------------------------- candidates
def _coincident_groups(x: FloatArray, tol: float) -> list[list[int]]:
    """Groups (sorted, size >= 2) of generators closer than tol to each other (transitively)."""
    n = len(x)
    if n < 2:
        return []
    if n <= 64:
        d2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(axis=2)
        ii, jj = np.nonzero(np.triu(d2 <= tol * tol, k=1))
        pairs = list(zip(ii.tolist(), jj.tolist()))
    else:
        pairs = list(cKDTree(x).query_pairs(tol))
    if not pairs:
        return []
    parent = list(range(n))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a, b in pairs:
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    groups: dict[int, list[int]] = {}
    for a in range(n):
        groups.setdefault(find(a), []).append(a)
    return [sorted(g) for g in groups.values() if len(g) > 1]


def _candidate_pairs(x: FloatArray) -> tuple[IntArray, IntArray]:
    """Directed candidate neighbour pairs (i, j), i != j, containing every Voronoi neighbour pair."""
    n = len(x)
    if n <= _ALL_PAIRS_MAX:
        ii, jj = np.nonzero(~np.eye(n, dtype=bool))
        return ii.astype(np.intp), jj.astype(np.intp)
    try:
        tri = Delaunay(x)
    except QhullError:
        return _collinear_pairs(x)
    indptr, indices = tri.vertex_neighbor_vertices
    ii = np.repeat(np.arange(n, dtype=np.intp), np.diff(indptr))
    jj = indices.astype(np.intp)
    if len(tri.coplanar):
        # points Qhull left out (near-duplicates): give them their nearest vertex's neighbourhood
        extra_i: list[int] = []
        extra_j: list[int] = []
        for p, _, v in tri.coplanar.tolist():
            hood = [v, *indices[indptr[v] : indptr[v + 1]].tolist()]
            for q in hood:
                if q != p:
                    extra_i += [p, q]
                    extra_j += [q, p]
        ii = np.concatenate([ii, np.array(extra_i, dtype=np.intp)])
        jj = np.concatenate([jj, np.array(extra_j, dtype=np.intp)])
        key = np.unique(ii * n + jj)
        ii, jj = key // n, key % n
    return ii, jj


def _collinear_pairs(x: FloatArray) -> tuple[IntArray, IntArray]:
    """Neighbours of collinear points: consecutive along the line (and ties at equal positions)."""
    n = len(x)
    centred = x - x.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    order = np.argsort(centred @ vt[0], kind="stable")
    # neighbours at distance 1 and 2 in sorted order cover coincident pairs on the line
    a = np.concatenate([order[:-1], order[:-2]])
    b = np.concatenate([order[1:], order[2:]])
    ii = np.concatenate([a, b]).astype(np.intp)
    jj = np.concatenate([b, a]).astype(np.intp)
    key = np.unique(ii * n + jj)
    return key // n, key % n


def _constraints(
    x: FloatArray, tol: float
) -> tuple[FloatArray, FloatArray, IntArray, NDArray[np.bool_]]:
    """Half-planes a.q <= b per cell, padded: a (N, C, 2), b (N, C), label (N, C), valid (N, C)."""
    n = len(x)
    ii, jj = _candidate_pairs(x)
    groups = _coincident_groups(x, tol)
    extra_a: list[FloatArray] = []
    extra_b: list[float] = []
    extra_i: list[int] = []
    if groups:
        gid = np.full(n, -1, dtype=np.intp)
        for g_index, g in enumerate(groups):
            gid[g] = g_index
        # members share their non-member candidates; bisectors between members are dropped
        add_i: list[int] = []
        add_j: list[int] = []
        for g in groups:
            hood = set(jj[np.isin(ii, g)].tolist()) | set(ii[np.isin(jj, g)].tolist())
            hood -= set(g)
            for m in g:
                for q in hood:
                    add_i += [m, q]
                    add_j += [q, m]
        ii = np.concatenate([ii, np.array(add_i, dtype=np.intp)])
        jj = np.concatenate([jj, np.array(add_j, dtype=np.intp)])
        keep = (gid[ii] < 0) | (gid[ii] != gid[jj])
        key = np.unique(ii[keep] * n + jj[keep])
        ii, jj = key // n, key % n
        for g in groups:
            m = len(g)
            p = x[g[0]]
            for k, member in enumerate(g):
                for ang, sign in ((2.0 * np.pi * k / m, 1.0), (2.0 * np.pi * (k + 1) / m, -1.0)):
                    u = np.array([np.cos(ang), np.sin(ang)])
                    a = sign * np.array([u[1], -u[0]])
                    extra_a.append(a)
                    extra_b.append(float(a @ p))
                    extra_i.append(member)
    a_pair = x[jj] - x[ii]
    b_pair = 0.5 * np.einsum("ij,ij->i", a_pair, x[jj] + x[ii])
    lab_pair = jj.copy()
    if extra_i:
        ii = np.concatenate([ii, np.array(extra_i, dtype=np.intp)])
        a_pair = np.concatenate([a_pair, np.array(extra_a)])
        b_pair = np.concatenate([b_pair, np.array(extra_b)])
        lab_pair = np.concatenate([lab_pair, np.full(len(extra_i), SPLIT, dtype=np.intp)])
    order = np.argsort(ii, kind="stable")
    ii, a_pair, b_pair, lab_pair = ii[order], a_pair[order], b_pair[order], lab_pair[order]
    deg = np.bincount(ii, minlength=n)
    c_max = int(deg.max()) if len(ii) else 0
    start = np.concatenate([[0], np.cumsum(deg)[:-1]])
    col = np.arange(len(ii)) - start[ii]
    a = np.zeros((n, c_max, 2))
    b = np.ones((n, c_max))
    lab = np.full((n, c_max), BOUNDARY, dtype=np.intp)
    valid = np.zeros((n, c_max), dtype=bool)
    a[ii, col] = a_pair
    b[ii, col] = b_pair
    lab[ii, col] = lab_pair
    valid[ii, col] = True
    return a, b, lab, valid


# --------------------------------------------------------------------------- clipping
def _clip(
    poly: FloatArray, cnt: IntArray, lab: IntArray, a: FloatArray, b: FloatArray, new_lab: IntArray
) -> tuple[FloatArray, IntArray, IntArray]:
    """Clip every padded convex polygon (R, W, 2) by its half-plane a (R, 2) . q <= b (R,)."""
    r, w = poly.shape[:2]
    k = np.arange(w)
    valid = k[None, :] < cnt[:, None]
    s = poly[..., 0] * a[:, None, 0] + poly[..., 1] * a[:, None, 1] - b[:, None]
    nxt = np.where(k[None, :] + 1 < cnt[:, None], k[None, :] + 1, 0)
    rows = np.arange(r)[:, None]
    pn = poly[rows, nxt]
    sn = s[rows, nxt]
    ins = s <= 0.0
    emit1 = valid & ins
    emit2 = valid & (ins != (sn <= 0.0))
    denom = np.where(emit2, s - sn, 1.0)
    t = np.where(emit2, s / denom, 0.0)
    xpt = poly + t[..., None] * (pn - poly)
    cand = np.stack([poly, xpt], axis=2).reshape(r, 2 * w, 2)
    mask = np.stack([emit1, emit2], axis=2).reshape(r, 2 * w)
    labs = np.stack([lab, np.where(ins, new_lab[:, None], lab)], axis=2).reshape(r, 2 * w)
    new_cnt = mask.sum(axis=1)
    w_out = max(int(new_cnt.max()), 1)
    pos = np.cumsum(mask, axis=1) - 1
    ri, ci = np.nonzero(mask)
    out = np.zeros((r, w_out, 2))
    out_lab = np.full((r, w_out), BOUNDARY, dtype=np.intp)
    out[ri, pos[ri, ci]] = cand[ri, ci]
    out_lab[ri, pos[ri, ci]] = labs[ri, ci]
    return out, new_cnt.astype(np.intp), out_lab


@cache
def _pair_index(m: int) -> tuple[IntArray, IntArray]:
    """All index pairs p < q of range(m)."""
    p, q = np.triu_indices(m, k=1)
    return p.astype(np.intp), q.astype(np.intp)


def enumerate_cells(
    positions_ned_m: FloatArray, region: ConvexRegion
) -> tuple[FloatArray, IntArray, IntArray]:
    """Clipped Voronoi cells by vertex enumeration, vectorised over all cells at once.

    Each cell is {q : a_c . q <= b_c} over Q's edges and its candidate constraints (bisectors with
    Delaunay neighbours, or all others for small N; split lines of coincident generators); its
    corners are the feasible pairwise intersections of the constraint lines, sorted by angle,
    with corners closer than 1e-9 of Q's diameter merged. A fixed number of array operations
    (cost ~ N * C^3 for C constraints per cell), so faster than sequential clipping up to a few
    hundred generators. Same outputs as ``clip_cells``.
    """
    x = positions_ned_m
    n = len(x)
    tol = 1e-9 * region.diameter_m
    k_q = len(region.vertices_ned_m)
    if n == 1:
        q = region.vertices_ned_m
        return q[None].copy(), np.array([k_q], dtype=np.intp), np.full((1, k_q), BOUNDARY, dtype=np.intp)
    a_c, b_c, lab_c, valid_c = _constraints(x, _COINCIDENT_REL * region.diameter_m)
    norm = np.sqrt(a_c[..., 0] * a_c[..., 0] + a_c[..., 1] * a_c[..., 1])
    valid_c &= norm > 0.0
    scale = np.where(valid_c, 1.0 / np.where(valid_c, norm, 1.0), 0.0)
    a_c = a_c * scale[..., None]
    b_c = np.where(valid_c, b_c * scale, 1.0)  # inactive rows: 0 . q <= 1, never tight
    a = np.concatenate([np.broadcast_to(region.normals, (n, k_q, 2)), a_c], axis=1)
    b = np.concatenate([np.broadcast_to(region.offsets_m, (n, k_q)), b_c], axis=1)
    labels = np.concatenate([np.full((n, k_q), BOUNDARY, dtype=np.intp), lab_c], axis=1)
    m = a.shape[1]
    pi, qi = _pair_index(m)
    a1, a2, b1, b2 = a[:, pi], a[:, qi], b[:, pi], b[:, qi]
    det = a1[..., 0] * a2[..., 1] - a1[..., 1] * a2[..., 0]
    ok = np.abs(det) > 1e-12
    det = np.where(ok, det, 1.0)
    vx = (b1 * a2[..., 1] - b2 * a1[..., 1]) / det
    vy = (a1[..., 0] * b2 - a2[..., 0] * b1) / det
    slack = vx[..., None] * a[:, None, :, 0] + vy[..., None] * a[:, None, :, 1] - b[:, None, :]
    feas = ok & (slack.max(axis=2) <= tol)
    cnt0 = feas.sum(axis=1)
    fcount = np.maximum(cnt0, 1)
    cx = np.where(feas, vx, 0.0).sum(axis=1) / fcount
    cy = np.where(feas, vy, 0.0).sum(axis=1) / fcount
    ang = np.where(feas, np.arctan2(vy - cy[:, None], vx - cx[:, None]), np.inf)
    order = np.argsort(ang, axis=1)
    w = max(int(cnt0.max()), 1)
    order = order[:, :w]
    rows = np.arange(n)[:, None]
    sx, sy = vx[rows, order], vy[rows, order]
    valid = np.arange(w)[None, :] < cnt0[:, None]
    # merge corners closer than tol to their predecessor in angle order, and the last to the first
    # (duplicates sit at the +-pi wrap of the angle)
    kk = np.arange(w)[None, :]
    dup = np.zeros((n, w), dtype=bool)
    if w > 1:
        dup[:, 1:] = np.hypot(sx[:, 1:] - sx[:, :-1], sy[:, 1:] - sy[:, :-1]) <= tol
        last = np.maximum(cnt0 - 1, 0)
        wrap = np.hypot(sx[:, 0] - sx[rows[:, 0], last], sy[:, 0] - sy[rows[:, 0], last]) <= tol
        dup |= (kk == last[:, None]) & (wrap & (cnt0 > 1))[:, None]
    dup &= valid
    if dup.any():
        keep = valid & ~dup
        cnt = keep.sum(axis=1)
        order2 = np.argsort(~keep, axis=1, kind="stable")
        w2 = max(int(cnt.max()), 1)
        order2 = order2[:, :w2]
        px, py = sx[rows, order2], sy[rows, order2]
    else:
        cnt, w2, px, py = cnt0, w, sx, sy
    poly = np.stack([px, py], axis=2)
    k = np.arange(w2)[None, :]
    nxt = np.where(k + 1 < cnt[:, None], k + 1, 0)
    tight = np.abs(px[..., None] * a[:, None, :, 0] + py[..., None] * a[:, None, :, 1] - b[:, None, :]) <= tol
    both = tight & tight[rows, nxt]
    lab = np.where(both.any(axis=2), labels[rows, np.argmax(both, axis=2)], BOUNDARY)
    cnt = np.where(cnt >= 3, cnt, 0)
    return poly, cnt.astype(np.intp), lab.astype(np.intp)


def scalar_cells(positions_ned_m: FloatArray, region: ConvexRegion) -> CellEdges | None:
    """Clipped Voronoi cells by clipping Q with every other generator's bisector, in plain Python.

    O(N^2) half-plane clips on Python floats: for a handful of generators this beats any array
    formulation (each numpy call costs about a microsecond). Same cells as ``clip_cells``;
    None when two generators are coincident (the array methods split their shared cell).
    """
    xs = positions_ned_m.tolist()
    n = len(xs)
    diam = region.diameter_m
    tol2 = (1e-9 * diam) ** 2
    coincident2 = (_COINCIDENT_REL * diam) ** 2
    # a corner is (north, east, label of the edge that starts at it)
    corners = [(u, v, BOUNDARY) for u, v in region.vertices_ned_m.tolist()]
    # every bisector once: a . q <= b for cell i is -a . q <= -b for cell j (negation is exact)
    lines: list[list[tuple[float, float, float, int]]] = [[] for _ in range(n)]
    for i in range(n):
        xi, yi = xs[i]
        for j in range(i + 1, n):
            xj, yj = xs[j]
            ax = xj - xi
            ay = yj - yi
            if ax * ax + ay * ay <= coincident2:
                return None
            b = 0.5 * (ax * (xj + xi) + ay * (yj + yi))
            lines[i].append((ax, ay, b, j))
            lines[j].append((-ax, -ay, -b, i))
    cells: list[list[tuple[float, float, int]]] = []
    for i in range(n):
        poly = corners
        for ax, ay, b, j in lines[i]:
            s = [ax * u + ay * v - b for u, v, _ in poly]
            if max(s) <= 0.0:
                continue
            out: list[tuple[float, float, int]] = []
            push = out.append
            prev = poly[-1]
            s_prev = s[-1]
            for cur, s_cur in zip(poly, s):
                # the edge prev -> cur crosses the bisector: its crossing starts an edge on the
                # bisector (leaving) or on the rest of the old edge (entering)
                if s_prev <= 0.0:
                    if s_cur > 0.0:
                        t = s_prev / (s_prev - s_cur)
                        push((prev[0] + t * (cur[0] - prev[0]), prev[1] + t * (cur[1] - prev[1]), j))
                elif s_cur <= 0.0:
                    t = s_prev / (s_prev - s_cur)
                    push((prev[0] + t * (cur[0] - prev[0]), prev[1] + t * (cur[1] - prev[1]), prev[2]))
                if s_cur <= 0.0:
                    push(cur)
                prev = cur
                s_prev = s_cur
            poly = out
            if not poly:
                break
        if len(poly) > 1:
            # drop a corner whose outgoing edge is shorter than tol (a crossing on a corner)
            prev = poly[-1]
            kept = []
            for cur in poly:
                if (cur[0] - prev[0]) ** 2 + (cur[1] - prev[1]) ** 2 > tol2:
                    kept.append(prev)
                prev = cur
            if len(kept) < len(poly):
                poly = kept
        cells.append(poly if len(poly) >= 3 else [])
    counts = [len(p) for p in cells]
    corners_flat = np.array([v for p in cells for corner in p for v in corner]).reshape(-1, 3)
    following: list[int] = []
    offset = 0
    for m in counts:
        following.extend(range(offset + 1, offset + m))
        if m:
            following.append(offset)
        offset += m
    start = np.ascontiguousarray(corners_flat[:, :2])
    cnt = np.array(counts, dtype=np.intp)
    return CellEdges(
        np.repeat(np.arange(n), cnt), start, start[following], corners_flat[:, 2].astype(np.intp), cnt
    )


@dataclass(frozen=True)
class CellEdges:
    """Every edge of N clipped cells: edge e of cell ``owner[e]`` runs from ``start[e]`` to
    ``end[e]`` (CCW), on the line labelled ``label[e]``; each cell's edges are contiguous and in
    order, starting at its first corner. counts (N,): corners (= edges) per cell, 0 if empty.
    """

    owner: IntArray
    start: FloatArray
    end: FloatArray
    label: IntArray
    counts: IntArray

    @classmethod
    def from_padded(cls, poly: FloatArray, cnt: IntArray, lab: IntArray) -> CellEdges:
        """From padded corners (N, W, 2), counts (N,) and labels (N, W)."""
        n, w = poly.shape[:2]
        k = np.arange(w)
        valid = k[None, :] < cnt[:, None]
        nxt = np.where(k[None, :] + 1 < cnt[:, None], k[None, :] + 1, 0)
        ri, ci = np.nonzero(valid)
        return cls(ri.astype(np.intp), poly[ri, ci], poly[ri, nxt[ri, ci]], lab[ri, ci], cnt)

    def padded(self) -> tuple[FloatArray, IntArray, IntArray]:
        """Padded corners (N, W, 2), counts (N,), labels (N, W) (padding: 0 and BOUNDARY)."""
        n = len(self.counts)
        w = max(int(self.counts.max(initial=0)), 1)
        offsets = np.cumsum(self.counts) - self.counts
        col = np.arange(len(self.owner)) - offsets[self.owner]
        poly = np.zeros((n, w, 2))
        poly[self.owner, col] = self.start
        lab = np.full((n, w), BOUNDARY, dtype=np.intp)
        lab[self.owner, col] = self.label
        return poly, self.counts, lab


def cell_edges(positions_ned_m: FloatArray, region: ConvexRegion) -> CellEdges:
    """The clipped Voronoi cells of ``clip_cells`` as flat edges (plain Python for few generators)."""
    if 1 < len(positions_ned_m) <= _SCALAR_MAX and fastpaths.ENABLED:
        small = scalar_cells(positions_ned_m, region)
        if small is not None:
            return small
    return CellEdges.from_padded(*_array_cells(positions_ned_m, region))


def clip_cells(
    positions_ned_m: FloatArray, region: ConvexRegion
) -> tuple[FloatArray, IntArray, IntArray]:
    """Padded clipped Voronoi cells: vertices (N, W, 2), counts (N,), edge labels (N, W)."""
    if 1 < len(positions_ned_m) <= _SCALAR_MAX and fastpaths.ENABLED:
        small = scalar_cells(positions_ned_m, region)
        if small is not None:
            return small.padded()
    return _array_cells(positions_ned_m, region)


def _array_cells(
    positions_ned_m: FloatArray, region: ConvexRegion
) -> tuple[FloatArray, IntArray, IntArray]:
    """``clip_cells`` on arrays: Q itself for one generator, else vertex enumeration or clipping."""
    x = positions_ned_m
    n = len(x)
    tol = _COINCIDENT_REL * region.diameter_m
    q = region.vertices_ned_m
    poly = np.broadcast_to(q, (n, len(q), 2)).copy()
    cnt = np.full(n, len(q), dtype=np.intp)
    lab = np.full((n, len(q)), BOUNDARY, dtype=np.intp)
    if n == 1:
        return poly, cnt, lab
    if n <= _ENUMERATE_MAX:
        return enumerate_cells(x, region)
    a, b, clab, valid = _constraints(x, tol)
    n_active = valid.sum(axis=0)
    for c in range(a.shape[1]):
        if n_active[c] == n:
            poly, cnt, lab = _clip(poly, cnt, lab, a[:, c], b[:, c], clab[:, c])
        else:
            rows = np.nonzero(valid[:, c])[0]
            p2, c2, l2 = _clip(poly[rows], cnt[rows], lab[rows], a[rows, c], b[rows, c], clab[rows, c])
            w = max(poly.shape[1], p2.shape[1])
            if w > poly.shape[1]:
                poly = np.pad(poly, ((0, 0), (0, w - poly.shape[1]), (0, 0)))
                lab = np.pad(lab, ((0, 0), (0, w - lab.shape[1])), constant_values=BOUNDARY)
            poly[rows] = 0.0
            poly[rows, : p2.shape[1]] = p2
            lab[rows] = BOUNDARY
            lab[rows, : l2.shape[1]] = l2
            cnt[rows] = c2
    poly, cnt, lab = _drop_short_edges(poly, cnt, lab, 1e-9 * region.diameter_m)
    cnt = np.where(cnt >= 3, cnt, 0)
    return poly, cnt, lab


def _drop_short_edges(
    poly: FloatArray, cnt: IntArray, lab: IntArray, tol: float
) -> tuple[FloatArray, IntArray, IntArray]:
    """Remove corner k where edge k (to corner k+1) is shorter than tol (clipping duplicates)."""
    n, w = poly.shape[:2]
    k = np.arange(w)[None, :]
    valid = k < cnt[:, None]
    nxt = np.where(k + 1 < cnt[:, None], k + 1, 0)
    rows = np.arange(n)[:, None]
    d = poly[rows, nxt] - poly
    short = valid & (np.hypot(d[..., 0], d[..., 1]) <= tol) & (cnt[:, None] > 1)
    if not short.any():
        return poly, cnt, lab
    keep = valid & ~short
    order = np.argsort(~keep, axis=1, kind="stable")
    new_cnt = keep.sum(axis=1).astype(np.intp)
    w2 = max(int(new_cnt.max()), 1)
    order = order[:, :w2]
    out = poly[rows, order]
    out_lab = lab[rows, order]
    pad = np.arange(w2)[None, :] >= new_cnt[:, None]
    out[pad] = 0.0
    out_lab[pad] = BOUNDARY
    return out, new_cnt, out_lab
