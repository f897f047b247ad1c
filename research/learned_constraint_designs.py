"""Candidate designs for a *learned constraint* built from training
orientations and a trained QuaternionSOM: is_valid(q, margin), correct(q)
(valid rows bit-identical, invalid rows moved onto the learned boundary),
signed_distance(q) (negative inside).

Self-contained research script; run with the project venv:

    /work/main/.venv/bin/python research/learned_constraint_designs.py [--quick] [--seeds 0 1 2]

Everything is seeded. Regions (limb = +x rotated by q; data are twist-free
shortest-arc quaternions, so most designs work on limb directions):

- cone:   limbs within 90 deg of +x (ideal: js.ConeConstraint(90)).
- kidney: cap(+x, 80 deg) minus the open cap(c2, 35 deg),
          c2 = (cos 70, sin 70, 0); ideal correction = nearest region point
          (exact candidate construction, cross-checked by brute force over
          200,000 boundary points).

Protocol per region and seed s: training = 5000 patterns (cone:
js.sample_cone(5000, 90, rng=s); kidney: rejection from cap(+x, 80) with
rng=s), SOM 30 x 30 random_state=s, test = js.sample_sphere(20000,
rng=1000 + s).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from scipy.spatial import ConvexHull, cKDTree

import jointsom as js

X = np.array([1.0, 0.0, 0.0])
TOL = 1e-9  # radians of slack on the learned boundary (outputs land on it)


# ----------------------------------------------------------------------------
# sphere geometry (limb directions, unit 3-vectors)
# ----------------------------------------------------------------------------

def unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def ang(a, b):
    # atan2 form: accurate for tiny angles (arccos loses ~1e-8 rad near 0)
    a, b = np.broadcast_arrays(a, b)
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


def log_map(p, v):
    """Tangent vectors (ambient coords) at p (..., 3) of points v (..., 3)."""
    c = np.sum(p * v, axis=-1, keepdims=True)
    perp = v - c * p
    n = np.linalg.norm(perp, axis=-1, keepdims=True)
    a = np.arctan2(n, c)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(n > 1e-15, perp * (a / n), 0.0)
    return t


def exp_map(p, t):
    n = np.linalg.norm(t, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        d = np.where(n > 1e-15, t / n, 0.0)
    return unit(p * np.cos(n) + d * np.sin(n))


def slerp(a, b, t):
    """Geodesic from a (t=0) to b (t=1); works for 3- and 4-vectors."""
    t = np.asarray(t, dtype=float)[..., None]
    c = np.clip(np.sum(a * b, axis=-1, keepdims=True), -1.0, 1.0)
    om = np.arccos(c)
    s = np.sin(om)
    with np.errstate(invalid="ignore", divide="ignore"):
        wa = np.where(s > 1e-12, np.sin((1 - t) * om) / s, 1 - t)
        wb = np.where(s > 1e-12, np.sin(t * om) / s, t)
    return unit(wa * a + wb * b)


def tangent_basis(p):
    """Orthonormal e1, e2 spanning the tangent plane at each p (n, 3)."""
    ref = np.where(np.abs(p[:, :1]) < 0.9, X, np.array([0.0, 1.0, 0.0]))
    e1 = unit(np.cross(p, ref))
    e2 = np.cross(p, e1)
    return e1, e2


# ----------------------------------------------------------------------------
# regions (ground truth)
# ----------------------------------------------------------------------------

class ConeRegion:
    name = "cone90"

    def __init__(self, deg=90.0):
        self.R = np.radians(deg)
        self.cone = js.ConeConstraint(deg)

    def is_valid(self, d):
        return ang(d, X) <= self.R + 1e-12

    def nearest(self, d):
        out = d.copy()
        bad = ~self.is_valid(d)
        out[bad] = slerp(X[None], d[bad], self.R / ang(d[bad], X))
        return out

    def train(self, n, seed):
        return js.sample_cone(n, 90, rng=seed)


class KidneyRegion:
    name = "kidney"

    def __init__(self, r1=80.0, c2_deg=70.0, r2=35.0):
        self.R1 = np.radians(r1)
        self.R2 = np.radians(r2)
        a = np.radians(c2_deg)
        self.c2 = np.array([np.cos(a), np.sin(a), 0.0])
        # the two corner points where the circles meet
        self.corners = self._corners()
        self._bf = None

    def is_valid(self, d, tol=1e-12):
        return (ang(d, X) <= self.R1 + tol) & (ang(d, self.c2) >= self.R2 - tol)

    def _corners(self):
        # points with x.p = cos R1 and c2.p = cos R2 on the unit sphere
        A = np.stack([X, self.c2])
        b = np.array([np.cos(self.R1), np.cos(self.R2)])
        p0 = np.linalg.lstsq(A, b, rcond=None)[0]
        n = np.cross(X, self.c2)
        n /= np.linalg.norm(n)
        s = np.sqrt(max(0.0, 1 - p0 @ p0))
        return np.stack([p0 + s * n, p0 - s * n])

    def boundary_points(self, m):
        """m points on the two boundary arcs (for brute force checks)."""
        out = []
        for centre, R, keep in ((X, self.R1, lambda p: ang(p, self.c2) >= self.R2),
                                (self.c2, self.R2, lambda p: ang(p, X) <= self.R1)):
            e1, e2 = tangent_basis(centre[None])
            phi = np.linspace(0, 2 * np.pi, 4 * m, endpoint=False)[:, None]
            p = np.cos(R) * centre + np.sin(R) * (np.cos(phi) * e1 + np.sin(phi) * e2)
            out.append(p[keep(p)])
        pts = np.concatenate(out)
        return pts[np.linspace(0, len(pts) - 1, m).astype(int)] if len(pts) > m else pts

    def nearest(self, d):
        out = d.copy()
        bad = ~self.is_valid(d)
        q = d[bad]
        cands = []
        # projection on the outer circle (radially from +x)
        a = ang(q, X)
        c1 = slerp(X[None], q, self.R1 / a)
        cands.append(c1)
        # nearest point on the inner circle (radially from c2, outwards)
        b = ang(q, self.c2)
        c2n = slerp(self.c2[None], q, self.R2 / np.maximum(b, 1e-12))
        cands.append(c2n)
        for c in self.corners:
            cands.append(np.broadcast_to(c, q.shape))
        best = np.full(len(q), np.inf)
        res = np.zeros_like(q)
        for c in cands:
            ok = self.is_valid(c, tol=1e-9)
            dist = np.where(ok, ang(q, c), np.inf)
            better = dist < best
            best = np.where(better, dist, best)
            res[better] = c[better]
        out[bad] = res
        return out

    def check_nearest(self, d, m=200_000):
        """Max disagreement (radians) of nearest() against brute force."""
        bad = ~self.is_valid(d)
        pts = self.boundary_points(m)
        _, j = cKDTree(pts).query(d[bad])
        return float(np.max(ang(self.nearest(d)[bad], d[bad]) - ang(pts[j], d[bad])))

    def train(self, n, seed):
        rng = np.random.default_rng(seed)
        got = []
        k = 0
        while k < n:
            v = js.sample_cone_directions(2 * n, 80, rng=rng)
            v = v[ang(v, self.c2) >= self.R2]
            got.append(v)
            k += len(v)
        return js.from_limb(np.concatenate(got)[:n])


# ----------------------------------------------------------------------------
# designs. Each has is_valid(q, margin=None), signed_distance(q), correct(q)
# on (n, 4) scalar-last quaternions. correct() returns the input rows
# bit-identically where is_valid is true.
# ----------------------------------------------------------------------------

def spacing(T, tree=None):
    """h: median leave-one-out nearest-neighbour angle of the training limbs."""
    tree = tree or cKDTree(T)
    c = tree.query(T, k=2)[0][:, 1]
    return float(np.median(2 * np.arcsin(c / 2)))


class Paper:
    name = "paper (winner prototype)"

    def __init__(self, som, train_q, **_):
        self.som = som

    def is_valid(self, q):
        return np.zeros(len(q), bool)

    def correct(self, q):
        return self.som.correct(q)


def _finish(q, valid, new_dirs):
    out = q.copy()
    out[~valid] = js.from_limb(new_dirs)
    return out


class PerNodeRadius:
    """Design 1: valid iff the 4-D distance to the winner <= margin * r_node,
    r_node = a quantile (1.0 = max) of the distances of the training
    patterns that node wins. Correction: bisection along the 4-D geodesic
    from q to its winner's normalised prototype until the test flips."""

    def __init__(self, som, train_q, quantile=1.0, margin=1.0, iters=30, pooled=False, **_):
        self.som, self.margin, self.iters = som, margin, iters
        self.name = f"1 {'global' if pooled else 'per-node'} radius (q={quantile:g}, x{margin:g})"
        W = som.prototypes_
        win = som.training_winners_.astype(int)
        d = np.linalg.norm(js.align_hemisphere(train_q) - W[win], axis=1)
        r = np.zeros(len(W))
        for i in range(len(W)):
            di = d[win == i]
            if len(di):
                r[i] = np.quantile(di, quantile)
        if pooled:  # one radius for every node: a quantile of all training distances
            r[:] = np.quantile(d, quantile)
        self.r = r
        self.W = unit(W)

    def signed_distance(self, q):
        # 4-D units, approximate (not a geodesic distance to the boundary)
        w = self.som.winner(q)
        return self.som.distance(q) - self.margin * self.r[w]

    def is_valid(self, q):
        return self.signed_distance(q) <= 0

    def correct(self, q):
        valid = self.is_valid(q)
        qi = q[~valid]
        tgt = self.W[self.som.winner(qi)]
        tgt = np.where(np.sum(tgt * qi, 1, keepdims=True) < 0, -tgt, tgt)
        lo = np.zeros(len(qi))  # invalid side
        hi = np.ones(len(qi))   # valid side (the prototype; checked below)
        for _ in range(self.iters):
            mid = 0.5 * (lo + hi)
            ok = self.is_valid(slerp(qi, tgt, mid))
            hi = np.where(ok, mid, hi)
            lo = np.where(ok, lo, mid)
        res = slerp(qi, tgt, hi)
        res = np.where(res[:, 3:4] < 0, -res, res)
        out = q.copy()
        out[~valid] = res
        return out


class ArcBoundary:
    """Shared machinery for designs whose learned region is bounded by a set
    of great-circle arcs on the limb sphere (design 2 polygon, design 5
    alpha shape): inside = crossing parity along the geodesic from an
    interior reference point; distance = to the nearest arc."""

    def _set_edges(self, A, B, p0):
        self.A, self.B, self.p0 = A, B, p0
        self.N = unit(np.cross(A, B))

    def _crossings(self, d):
        # does the arc p0 -> d cross arc A -> B ?  (vectorised over d x edges)
        A, B, N = self.A[None], self.B[None], self.N[None]
        n1 = unit(np.cross(np.broadcast_to(self.p0, d.shape), d))[:, None]
        P = d[:, None]
        P0 = self.p0[None, None]
        Xs = np.cross(n1, N)
        nx = np.linalg.norm(Xs, axis=-1, keepdims=True)
        Xs = Xs / np.maximum(nx, 1e-300)
        cnt = np.zeros(len(d), int)
        for s in (1.0, -1.0):
            Y = s * Xs
            on1 = (np.sum(np.cross(P0, Y) * n1, -1) >= 0) & (np.sum(np.cross(Y, P) * n1, -1) >= 0)
            on2 = (np.sum(np.cross(A, Y) * N, -1) >= 0) & (np.sum(np.cross(Y, B) * N, -1) >= 0)
            cnt += np.sum(on1 & on2 & (nx[..., 0] > 1e-15), axis=1)
        return cnt

    def _nearest_on_arcs(self, d):
        A, B, N = self.A[None], self.B[None], self.N[None]
        P = d[:, None]
        foot = P - np.sum(P * N, -1, keepdims=True) * N
        foot = foot / np.maximum(np.linalg.norm(foot, axis=-1, keepdims=True), 1e-300)
        inside = (np.sum(np.cross(A, foot) * N, -1) >= 0) & (np.sum(np.cross(foot, B) * N, -1) >= 0)
        cand = [np.where(inside[..., None], foot, A), np.broadcast_to(B, foot.shape)]
        best_d = np.full(len(d), np.inf)
        best_p = np.zeros_like(d)
        for c in cand:
            dist = ang(P, c)
            j = np.argmin(dist, axis=1)
            dj = dist[np.arange(len(d)), j]
            better = dj < best_d
            best_d = np.where(better, dj, best_d)
            best_p[better] = c[np.arange(len(d)), j][better]
        return best_d, best_p

    def _sd_and_foot(self, d, chunk=1000):
        sd = np.empty(len(d))
        foot = np.empty_like(d)
        for s in range(0, len(d), chunk):
            dd = d[s:s + chunk]
            inside = self._crossings(dd) % 2 == 0
            dist, p = self._nearest_on_arcs(dd)
            sd[s:s + chunk] = np.where(inside, -dist, dist)
            foot[s:s + chunk] = p
        return sd, foot

    def signed_distance(self, q):
        return self._sd_and_foot(js.limb(q))[0]

    def is_valid(self, q):
        return self.signed_distance(q) <= self.margin + TOL

    def correct(self, q):
        d = js.limb(q)
        sd, foot = self._sd_and_foot(d)
        valid = sd <= self.margin + TOL
        dd, ff, s = d[~valid], foot[~valid], sd[~valid]
        # nearest point of the region dilated by `margin`: on the geodesic to
        # the nearest boundary point, `margin` short of it (margin < 0: past it)
        new = slerp(dd, ff, 1.0 - self.margin / s)
        return _finish(q, valid, new)


class EdgePolygon(ArcBoundary):
    """Design 2: the lattice border nodes, each pushed outward to the most
    extreme training pattern of its Voronoi cell along the outward
    direction (inner lattice neighbour -> edge node, in the tangent plane),
    joined into a spherical polygon."""

    def __init__(self, som, train_q, push=True, margin=0.0, strip=False, **_):
        self.margin = margin
        how = "strip-pushed" if strip else "cell-pushed" if push else "raw"
        self.name = f"2 edge polygon ({how}, m={np.degrees(margin):.2f}deg)"
        tree = cKDTree(js.limb(train_q))
        rows, cols, _ = som.shape_
        L = js.limb(unit(som.prototypes_))
        win = som.training_winners_.astype(int)
        T = js.limb(train_q)
        border = ([(0, c) for c in range(cols)] + [(r, cols - 1) for r in range(1, rows)]
                  + [(rows - 1, c) for c in range(cols - 2, -1, -1)] + [(r, 0) for r in range(rows - 2, 0, -1)])
        V = []
        for r, c in border:
            e = L[r * cols + c]
            ri = r + (1 if r == 0 else -1 if r == rows - 1 else 0)
            ci = c + (1 if c == 0 else -1 if c == cols - 1 else 0)
            if push:
                u = -log_map(e, L[ri * cols + ci])
                u /= np.linalg.norm(u)
                if strip:
                    # every training limb in a strip of half-width 2 deg along u
                    pts = T[tree.query_ball_point(e, 2 * np.sin(np.radians(20) / 2))]
                    t = log_map(e[None], pts)
                    lat = t - np.outer(t @ u, u)
                    pts = pts[np.linalg.norm(lat, axis=1) <= np.radians(2)]
                else:
                    pts = T[win == r * cols + c]
                if len(pts):
                    s = np.max(log_map(e[None], pts) @ u)
                    e = exp_map(e, s * u)
            V.append(e)
        V = np.array(V)
        self.V = V
        # interior reference: limb of the central node
        p0 = L[(rows // 2) * cols + cols // 2]
        self._set_edges(V, np.roll(V, -1, axis=0), p0)
        self.diag = self._diagnostics(V, p0)

    def _diagnostics(self, V, p0):
        e1, e2 = tangent_basis(p0[None])
        t = log_map(p0[None], V)
        az = np.arctan2(t @ e2[0], t @ e1[0])
        step = np.angle(np.exp(1j * (np.roll(az, -1) - az)))   # closed loop, wrapped steps
        sgn = np.sign(np.sum(step))
        reversals = int(np.sum(np.sign(step) != sgn))
        winding = np.sum(step) / (2 * np.pi)
        # self-intersections between non-adjacent edges
        A, B = V, np.roll(V, -1, axis=0)
        m = len(V)
        inter = 0
        N = unit(np.cross(A, B))
        for i in range(m):
            for j in range(i + 2, m):
                if i == 0 and j == m - 1:
                    continue
                Xs = unit(np.cross(N[i], N[j]))
                for Y in (Xs, -Xs):
                    if (np.dot(np.cross(A[i], Y), N[i]) >= 0 and np.dot(np.cross(Y, B[i]), N[i]) >= 0
                            and np.dot(np.cross(A[j], Y), N[j]) >= 0 and np.dot(np.cross(Y, B[j]), N[j]) >= 0):
                        inter += 1
        return {"vertices": m, "azimuth_reversals": reversals, "winding": round(float(winding), 3),
                "self_intersections": inter, "min_step_deg": float(np.degrees(np.min(np.abs(step)))),
                "max_step_deg": float(np.degrees(np.max(np.abs(step))))}


class AlphaShape(ArcBoundary):
    """Design 5 (extra): the spherical Delaunay triangulation of the
    training limbs (their 3-D convex hull), keeping triangles whose
    circumradius <= alpha; boundary = edges of exactly one kept triangle."""

    def __init__(self, som, train_q, alpha_factor=5.0, margin_h=0.0, **_):
        T = js.limb(train_q)
        h = spacing(T)
        self.margin = margin_h * h
        alpha = alpha_factor * h
        self.name = f"5 alpha shape (alpha={alpha_factor:g}h, m={margin_h:g}h={np.degrees(self.margin):.2f}deg)"
        hull = ConvexHull(T)
        S = hull.simplices
        a, b, c = T[S[:, 0]], T[S[:, 1]], T[S[:, 2]]
        n = unit(np.cross(b - a, c - a))
        n = np.where(np.sum(n * a, 1, keepdims=True) < 0, -n, n)  # circumcentre
        circ = ang(n, a)
        keep = (circ <= alpha) & (np.sum(n * a, 1) > 0)
        S = S[keep]
        # orient each kept triangle counter-clockwise seen from outside
        a, b, c = T[S[:, 0]], T[S[:, 1]], T[S[:, 2]]
        flip = np.sum(np.cross(b - a, c - a) * a, 1) < 0
        S[flip] = S[flip][:, [0, 2, 1]]
        E = np.concatenate([S[:, [0, 1]], S[:, [1, 2]], S[:, [2, 0]]])
        key = {tuple(e) for e in E.tolist()}
        bnd = np.array([e for e in E.tolist() if (e[1], e[0]) not in key])
        self.n_tri, self.n_edges = len(S), len(bnd)
        k = np.argmax(np.sum(T[S].mean(1) * unit(T.mean(0)), 1))
        p0 = unit(T[S[k]].mean(0))
        self._set_edges(T[bnd[:, 0]], T[bnd[:, 1]], p0)


class LocalHull:
    """Design 3: k nearest training limbs, log-mapped to the tangent plane
    at the query; valid iff the origin is inside their convex hull (within
    margin); correction = project onto the hull, map back, repeat."""

    def __init__(self, som, train_q, k=16, margin_h=0.0, iters=12, **_):
        self.T = js.limb(train_q)
        self.tree = cKDTree(self.T)
        h = spacing(self.T, self.tree)
        self.k, self.margin, self.iters = k, margin_h * h, iters
        self.name = f"3 local hull (k={k}, m={margin_h:g}h={np.degrees(self.margin):.2f}deg)"
        i, j = np.triu_indices(k, 1)
        self.pi, self.pj = i, j

    def _tangent(self, d):
        _, idx = self.tree.query(d, k=self.k)
        nb = self.T[idx]                                 # (n, k, 3)
        t = log_map(d[:, None], nb)                      # (n, k, 3)
        e1, e2 = tangent_basis(d)
        return np.stack([np.sum(t * e1[:, None], -1), np.sum(t * e2[:, None], -1)], -1), e1, e2

    def _sd_foot(self, d, chunk=None):
        """signed distance of the origin to the hull (negative inside) and
        the nearest hull point (2-D, tangent coords)."""
        chunk = chunk or max(50, int(4e6 // (len(self.pi) * self.k)))
        sd = np.empty(len(d))
        foot = np.empty((len(d), 2))
        E1 = np.empty((len(d), 3))
        E2 = np.empty((len(d), 3))
        for s in range(0, len(d), chunk):
            P, e1, e2 = self._tangent(d[s:s + chunk])
            a, b = P[:, self.pi], P[:, self.pj]          # all point pairs
            ab = b - a
            L2 = np.maximum(np.sum(ab * ab, -1), 1e-300)
            # hull edges: all points on one side of the pair's line
            cr = (ab[..., None, 0] * (P[:, None, :, 1] - a[..., None, 1])
                  - ab[..., None, 1] * (P[:, None, :, 0] - a[..., None, 0]))
            tol = 1e-12
            is_edge = np.all(cr >= -tol, -1) | np.all(cr <= tol, -1)
            # origin side of each edge line and distance to the segment
            t = np.clip(-np.sum(a * ab, -1) / L2, 0, 1)
            f = a + t[..., None] * ab
            dist = np.linalg.norm(f, axis=-1)
            side0 = ab[..., 0] * (-a[..., 1]) - ab[..., 1] * (-a[..., 0])
            sideP = np.sum(cr, -1)  # sign of the hull's side
            outside_edge = is_edge & (side0 * sideP < 0)
            out = np.any(outside_edge, -1)
            dist_e = np.where(is_edge, dist, np.inf)
            j = np.argmin(dist_e, -1)
            r = np.arange(len(P))
            dmin = dist_e[r, j]
            sd[s:s + chunk] = np.where(out, dmin, -dmin)
            foot[s:s + chunk] = f[r, j]
            E1[s:s + chunk], E2[s:s + chunk] = e1, e2
        return sd, foot, E1, E2

    def signed_distance(self, q):
        return self._sd_foot(js.limb(q))[0]

    def is_valid(self, q):
        return self.signed_distance(q) <= self.margin + TOL

    def correct(self, q):
        d = js.limb(q)
        sd, foot, e1, e2 = self._sd_foot(d)
        valid = sd <= self.margin + TOL
        x = d[~valid]
        ft, E1, E2, s = foot[~valid], e1[~valid], e2[~valid], sd[~valid]
        active = np.ones(len(x), bool)
        for _ in range(self.iters):
            if not active.any():
                break
            a = np.where(active)[0]
            # move to the hull point, `margin` short of it, plus a 1e-9 rad nudge inwards
            frac = 1.0 - (self.margin - 1e-9) / s[a]
            tv = (ft[a, :1] * E1[a] + ft[a, 1:] * E2[a]) * frac[:, None]
            x[a] = exp_map(x[a], tv)
            s2, f2, e12, e22 = self._sd_foot(x[a])
            ft[a], E1[a], E2[a], s[a] = f2, e12, e22, s2
            active[a] = s2 > self.margin + TOL
        self.unconverged = int(active.sum())
        return _finish(q, valid, x)


class KNNRadius:
    """Design 4 (baseline): valid iff within r of the nearest training limb,
    r = margin * quantile of the leave-one-out nearest-neighbour distances.
    Correction: 'nearest' = the nearest training limb; 'bisect' = bisection
    along the geodesic to it until the test flips (onto the union of caps)."""

    def __init__(self, som, train_q, quantile=0.99, margin=1.0, mode="bisect", iters=30, **_):
        self.T = js.limb(train_q)
        self.tree = cKDTree(self.T)
        nn = self.tree.query(self.T, k=2)[0][:, 1]
        self.r = margin * 2 * np.arcsin(np.quantile(nn, quantile) / 2)
        self.mode, self.iters = mode, iters
        self.name = f"4 kNN radius (q={quantile:g}, x{margin:g}, {mode})"

    def _dist(self, d):
        c, j = self.tree.query(d)
        return 2 * np.arcsin(np.minimum(c / 2, 1.0)), j

    def signed_distance(self, q):
        # distance to the union of caps: exact outside, approximate inside
        return self._dist(js.limb(q))[0] - self.r

    def is_valid(self, q):
        return self.signed_distance(q) <= 0

    def correct(self, q):
        d = js.limb(q)
        dist, j = self._dist(d)
        valid = dist <= self.r
        x, tgt = d[~valid], self.T[j[~valid]]
        if self.mode == "nearest":
            return _finish(q, valid, tgt)
        lo, hi = np.zeros(len(x)), np.ones(len(x))
        for _ in range(self.iters):
            mid = 0.5 * (lo + hi)
            ok = self._dist(slerp(x, tgt, mid))[0] <= self.r
            hi = np.where(ok, mid, hi)
            lo = np.where(ok, lo, mid)
        return _finish(q, valid, slerp(x, tgt, hi))


# ----------------------------------------------------------------------------
# evaluation
# ----------------------------------------------------------------------------

def evaluate(design, region, test_q):
    d_in = js.limb(test_q)
    ideal_valid = region.is_valid(d_in)
    ideal = region.nearest(d_in)
    t0 = time.perf_counter()
    out = design.correct(test_q)
    dt = time.perf_counter() - t0
    changed = np.any(out != test_q, axis=1)
    e3 = np.linalg.norm(js.limb(out) - ideal, axis=1)
    row = {
        "e3_mean": e3.mean(), "e3_rms": np.sqrt((e3 ** 2).mean()),
        "e3_inv": e3[~ideal_valid].mean(),
        # how much farther the output is from the input than the ideal's (radians)
        "excess": (ang(d_in, js.limb(out)) - ang(d_in, ideal))[~ideal_valid].mean(),
        "valid_changed": changed[ideal_valid].mean(),
        "invalid_accepted": (~changed)[~ideal_valid].mean(),
        "us_per_query": 1e6 * dt / len(test_q),
    }
    if not isinstance(design, Paper):
        # consistency: is_valid agrees with "unchanged", outputs are valid, on the boundary
        iv = design.is_valid(test_q)
        row["isvalid_mismatch"] = int(np.sum(iv == changed))
        sd_out = design.signed_distance(out[changed]) if changed.any() else np.zeros(0)
        margin = getattr(design, "margin", 0.0)
        if isinstance(design, (PerNodeRadius, KNNRadius)):
            margin = 0.0
        row["out_invalid"] = int(np.sum(~design.is_valid(out[changed]))) if changed.any() else 0
        row["out_off_bnd"] = float(np.max(np.abs(sd_out - margin))) if len(sd_out) else 0.0
    return row


def fmt_row(region, seed, name, r):
    s = (f"| {region} | {seed} | {name} | {r['e3_mean']:.4f} | {r['e3_rms']:.4f} | {r['e3_inv']:.4f} | {r['excess']:.4f} | "
         f"{100 * r['valid_changed']:.2f} | {100 * r['invalid_accepted']:.2f} | {r['us_per_query']:.1f} |")
    if "out_invalid" in r:
        s += f" {r['out_invalid']} | {r['out_off_bnd']:.1e} |"
    else:
        s += " - | - |"
    return s


HEADER = ("| region | seed | design | e3 mean | e3 RMS | e3 mean (invalid inputs) | excess dist (invalid, rad) | valid changed % | "
          "invalid accepted % | us/query | outputs failing own is_valid | max abs(sd(out) - margin) |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|---|")


def designs_for(which):
    deg = np.radians
    full = [
        (Paper, {}),
        (PerNodeRadius, dict(quantile=1.0, margin=1.0)),
        (PerNodeRadius, dict(quantile=1.0, margin=1.5)),
        (PerNodeRadius, dict(quantile=0.99, margin=1.0, pooled=True)),
        (EdgePolygon, dict(push=False, margin=0.0)),
        (EdgePolygon, dict(push=True, margin=0.0)),
        (EdgePolygon, dict(push=True, strip=True, margin=0.0)),
        (LocalHull, dict(k=8, margin_h=0.5)),
        (LocalHull, dict(k=16, margin_h=0.0)),
        (LocalHull, dict(k=16, margin_h=0.25)),
        (LocalHull, dict(k=16, margin_h=0.5)),
        (LocalHull, dict(k=16, margin_h=1.0)),
        (LocalHull, dict(k=30, margin_h=0.5)),
        (KNNRadius, dict(quantile=0.99, margin=1.0, mode="nearest")),
        (KNNRadius, dict(quantile=0.99, margin=1.0, mode="bisect")),
        (AlphaShape, dict(alpha_factor=5.0, margin_h=0.0)),
        (AlphaShape, dict(alpha_factor=5.0, margin_h=0.5)),
    ]
    best = [
        (Paper, {}),
        (PerNodeRadius, dict(quantile=1.0, margin=1.5)),
        (PerNodeRadius, dict(quantile=0.99, margin=1.0, pooled=True)),
        (EdgePolygon, dict(push=True, strip=True, margin=0.0)),
        (LocalHull, dict(k=16, margin_h=0.0)),
        (LocalHull, dict(k=16, margin_h=0.5)),
        (KNNRadius, dict(quantile=0.99, margin=1.0, mode="bisect")),
        (AlphaShape, dict(alpha_factor=5.0, margin_h=0.5)),
    ]
    return full if which == "full" else best


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--regions", nargs="+", default=["cone90", "kidney"])
    ap.add_argument("--n-test", type=int, default=20000)
    ap.add_argument("--designs", choices=["full", "best"], default="full")
    args = ap.parse_args(argv)
    regions = {"cone90": ConeRegion(), "kidney": KidneyRegion()}
    print(HEADER)
    diags = []
    for rname in args.regions:
        region = regions[rname]
        for seed in args.seeds:
            train = region.train(5000, seed)
            som = js.QuaternionSOM(30, 30, random_state=seed).fit(train)
            test = js.sample_sphere(args.n_test, rng=1000 + seed)
            if rname == "kidney":
                diags.append(f"kidney seed {seed}: nearest() vs brute force (200k boundary pts) max excess "
                             f"{region.check_nearest(js.limb(test)):.2e} rad")
            else:
                chk = js.evaluate(som, test, region.cone)["e3_mean"]
                diags.append(f"cone seed {seed}: paper e3_mean via js.evaluate {chk:.4f}")
            for cls, kw in designs_for(args.designs):
                t0 = time.perf_counter()
                d = cls(som, train, **kw)
                build = time.perf_counter() - t0
                r = evaluate(d, region, test)
                if r.get("isvalid_mismatch"):
                    diags.append(f"{rname} seed {seed} {d.name}: is_valid disagrees with 'unchanged' on {r['isvalid_mismatch']} rows")
                print(fmt_row(rname, seed, d.name, r), flush=True)
                if isinstance(d, EdgePolygon):
                    diags.append(f"{rname} seed {seed} {d.name}: border {d.diag}")
                if isinstance(d, AlphaShape):
                    diags.append(f"{rname} seed {seed} {d.name}: {d.n_tri} triangles, {d.n_edges} boundary edges, build {build:.2f}s")
                if isinstance(d, LocalHull):
                    diags.append(f"{rname} seed {seed} {d.name}: unconverged corrections {d.unconverged}")
    print()
    for line in diags:
        print("-", line)


if __name__ == "__main__":
    sys.exit(main())
