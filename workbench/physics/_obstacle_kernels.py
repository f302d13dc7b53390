"""Compiled occlusion and obstacle-reflection tests (numba), beside the ray kernel.

Three kernels, all over plain arrays:

- :func:`image_copies` (build time): for every image source, the mirrored
  copies of the obstacles' bounding boxes that its unfolded ray can cross for
  some receiver in a region. The unfolded segment from an image to the receiver
  crosses the room's mirrored cells; inside each cell the obstacles appear
  mirrored, and an axis-aligned box mirrored in axis-aligned walls is again an
  axis-aligned box. So a folded polyline of ``order + 1`` segments is blocked
  exactly when the one straight unfolded segment crosses one of these copies.
  Copies that no segment from the image into the region can reach are dropped
  here (an exact test: the set of such segments is, at parameter t, the box
  ``I + t (R - I)``), so the hot path tests few.
- :func:`occlude_images` (hot path): zeroes the amplitude of every (receiver,
  image) ray whose unfolded segment crosses a copy: slab test on the copy's box,
  exact for a box obstacle; for a mesh the segment is mapped back into the room
  and tested against its triangles (Moeller-Trumbore).
- :func:`rays_obstacles_kernel` (hot path, float32): the ray kernel fused with
  the same occlusion test for many receivers, in blocks of :data:`BLOCK`
  receivers per image so the slab test of one copy runs over the block in
  SIMD lanes (copies no segment into the block's box can reach are skipped);
  the mesh copies whose box is hit are then checked triangle by triangle, one
  receiver at a time; then the reflector checks. :func:`occlude_images` is
  the scalar version (used in float64 by
  :func:`~workbench.physics.rays.arrivals`); the tests compare the two.
- :func:`validate_reflectors` (hot path): for each obstacle face plane (its
  image of the base station is an extra source of the ray kernel), zeroes the
  rays whose receiver is behind the plane, whose reflection point is not on the
  face, or whose two legs cross an obstacle.

A segment touching a surface at its end (a leg leaving its reflection point)
is not blocked: the hit must lie in the open parameter interval (EPS, 1 - EPS).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ._kernels import ray_row

#: Parametric tolerance of the segment tests: hits within EPS of either end are ignored.
EPS = 1e-5


@numba.njit(cache=True, inline="always")
def _slab(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float,
          lo0: float, lo1: float, lo2: float, hi0: float, hi1: float, hi2: float) -> bool:
    """Whether segment a -> b crosses the open box (lo, hi) for t in (EPS, 1 - EPS)."""
    t_in = EPS
    t_out = 1.0 - EPS
    for k in range(3):
        if k == 0:
            a, d, lo, hi = a0, b0 - a0, lo0, hi0
        elif k == 1:
            a, d, lo, hi = a1, b1 - a1, lo1, hi1
        else:
            a, d, lo, hi = a2, b2 - a2, lo2, hi2
        if abs(d) < 1e-12:
            if a <= lo or a >= hi:
                return False
        else:
            inv = 1.0 / d
            t1 = (lo - a) * inv
            t2 = (hi - a) * inv
            if t1 > t2:
                t1, t2 = t2, t1
            t_in = max(t_in, t1)
            t_out = min(t_out, t2)
            if t_in >= t_out:
                return False
    return t_in < t_out


@numba.njit(cache=True, inline="always")
def _triangles_hit(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float,
                   tri: np.ndarray, start: int, stop: int) -> bool:
    """Whether segment a -> b crosses one of ``tri[start:stop]`` ((T, 9): p0, p1, p2)."""
    d0, d1, d2 = b0 - a0, b1 - a1, b2 - a2
    for i in range(start, stop):
        p0, p1, p2 = tri[i, 0], tri[i, 1], tri[i, 2]
        e10, e11, e12 = tri[i, 3] - p0, tri[i, 4] - p1, tri[i, 5] - p2
        e20, e21, e22 = tri[i, 6] - p0, tri[i, 7] - p1, tri[i, 8] - p2
        h0 = d1 * e22 - d2 * e21
        h1 = d2 * e20 - d0 * e22
        h2 = d0 * e21 - d1 * e20
        det = e10 * h0 + e11 * h1 + e12 * h2
        if abs(det) < 1e-14:
            continue
        f = 1.0 / det
        s0, s1, s2 = a0 - p0, a1 - p1, a2 - p2
        u = f * (s0 * h0 + s1 * h1 + s2 * h2)
        if u < 0.0 or u > 1.0:
            continue
        q0 = s1 * e12 - s2 * e11
        q1 = s2 * e10 - s0 * e12
        q2 = s0 * e11 - s1 * e10
        v = f * (d0 * q0 + d1 * q1 + d2 * q2)
        if v < 0.0 or u + v > 1.0:
            continue
        t = f * (e20 * q0 + e21 * q1 + e22 * q2)
        if EPS < t < 1.0 - EPS:
            return True
    return False


@numba.njit(cache=True)
def _segment_blocked(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float,
                     lo: np.ndarray, hi: np.ndarray, tri_ptr: np.ndarray, tri: np.ndarray) -> bool:
    """Whether the room segment a -> b crosses any obstacle (boxes exact, meshes by triangles)."""
    for o in range(lo.shape[0]):
        if _slab(a0, a1, a2, b0, b1, b2, lo[o, 0], lo[o, 1], lo[o, 2], hi[o, 0], hi[o, 1],
                 hi[o, 2]):
            if tri_ptr[o] == tri_ptr[o + 1]:
                return True
            if _triangles_hit(a0, a1, a2, b0, b1, b2, tri, tri_ptr[o], tri_ptr[o + 1]):
                return True
    return False


@numba.njit(cache=True)
def _interval(t_lo: float, t_hi: float, a: float, b: float) -> tuple[float, float]:
    """Intersect [t_lo, t_hi] with {t : a t <= b}."""
    if a > 1e-15:
        t_hi = min(t_hi, b / a)
    elif a < -1e-15:
        t_lo = max(t_lo, b / a)
    elif b < 0.0:
        t_hi = -1.0
    return t_lo, t_hi


@numba.njit(cache=True)
def image_copies(
    img: np.ndarray,  # (M, 3) float64 image positions
    size: np.ndarray,  # (3,) room size
    lo: np.ndarray,  # (O, 3) obstacle bounds
    hi: np.ndarray,  # (O, 3)
    r_lo: np.ndarray,  # (3,) region of the receivers
    r_hi: np.ndarray,  # (3,)
    margin: float,  # grows every copy, m
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per image, the obstacle copies its unfolded rays into the region can cross.

    Returns ``ptr (M + 1,)`` and, per copy, ``c_lo, c_hi (C, 3)`` its box in
    unfolded coordinates, ``c_obs (C,)`` the obstacle, and ``c_sign, c_off
    (C, 3)`` the map back into the room: ``room = sign * unfolded + off``.
    """
    n_m = img.shape[0]
    n_o = lo.shape[0]
    ptr = np.zeros(n_m + 1, dtype=np.int64)
    cap = 64
    c_lo = np.empty((cap, 3))
    c_hi = np.empty((cap, 3))
    c_obs = np.empty(cap, dtype=np.int64)
    c_sign = np.empty((cap, 3))
    c_off = np.empty((cap, 3))
    n_c = 0
    cell = np.empty(3, dtype=np.int64)
    box_lo = np.empty(3)
    box_hi = np.empty(3)
    sgn = np.empty(3)
    off = np.empty(3)
    for m in range(n_m):
        for k in range(3):
            cell[k] = int(math.floor(img[m, k] / size[k]))
        j0s = min(cell[0], 0)
        j1s = min(cell[1], 0)
        j2s = min(cell[2], 0)
        for j0 in range(j0s, max(cell[0], 0) + 1):
            for j1 in range(j1s, max(cell[1], 0) + 1):
                for j2 in range(j2s, max(cell[2], 0) + 1):
                    for o in range(n_o):
                        t_lo, t_hi = 0.0, 1.0
                        for k in range(3):
                            j = j0 if k == 0 else (j1 if k == 1 else j2)
                            length = size[k]
                            if j % 2 == 0:
                                box_lo[k] = lo[o, k] + j * length - margin
                                box_hi[k] = hi[o, k] + j * length + margin
                                sgn[k] = 1.0
                                off[k] = -j * length
                            else:
                                box_lo[k] = (j + 1) * length - hi[o, k] - margin
                                box_hi[k] = (j + 1) * length - lo[o, k] + margin
                                sgn[k] = -1.0
                                off[k] = (j + 1) * length
                            i_k = img[m, k]
                            # I + t (r_lo - I) <= box_hi and I + t (r_hi - I) >= box_lo
                            t_lo, t_hi = _interval(t_lo, t_hi, r_lo[k] - i_k, box_hi[k] - i_k)
                            t_lo, t_hi = _interval(t_lo, t_hi, -(r_hi[k] - i_k), i_k - box_lo[k])
                        if t_lo > t_hi:
                            continue
                        if n_c == cap:
                            cap *= 2
                            c_lo2 = np.empty((cap, 3))
                            c_hi2 = np.empty((cap, 3))
                            c_obs2 = np.empty(cap, dtype=np.int64)
                            c_sign2 = np.empty((cap, 3))
                            c_off2 = np.empty((cap, 3))
                            c_lo2[:n_c] = c_lo[:n_c]
                            c_hi2[:n_c] = c_hi[:n_c]
                            c_obs2[:n_c] = c_obs[:n_c]
                            c_sign2[:n_c] = c_sign[:n_c]
                            c_off2[:n_c] = c_off[:n_c]
                            c_lo, c_hi, c_obs, c_sign, c_off = c_lo2, c_hi2, c_obs2, c_sign2, c_off2
                        c_lo[n_c] = box_lo
                        c_hi[n_c] = box_hi
                        c_obs[n_c] = o
                        c_sign[n_c] = sgn
                        c_off[n_c] = off
                        n_c += 1
        ptr[m + 1] = n_c
    return ptr, c_lo[:n_c].copy(), c_hi[:n_c].copy(), c_obs[:n_c].copy(), c_sign[:n_c].copy(), \
        c_off[:n_c].copy()


@numba.njit(parallel=True, cache=True)
def occlude_images(
    x: np.ndarray,  # (P, 3) receivers
    img: np.ndarray,  # (3, M') sources; the first M = ptr.size - 1 are the wall images
    ptr: np.ndarray,  # (M + 1,) int64 copies of image m: ptr[m] .. ptr[m + 1]
    c_lo: np.ndarray,  # (C, 3) float64
    c_hi: np.ndarray,  # (C, 3)
    c_obs: np.ndarray,  # (C,) int64
    c_sign: np.ndarray,  # (C, 3)
    c_off: np.ndarray,  # (C, 3)
    tri_ptr: np.ndarray,  # (O + 1,) int64 triangles of obstacle o (none for a box)
    tri: np.ndarray,  # (T, 9) float64 mesh triangles in room coordinates
    amp: np.ndarray,  # (P, M') amplitudes, zeroed in place where blocked
) -> None:
    n_p = x.shape[0]
    n_m = ptr.size - 1
    for p in numba.prange(n_p):
        x0, x1, x2 = float(x[p, 0]), float(x[p, 1]), float(x[p, 2])
        for m in range(n_m):
            if amp[p, m] == 0:
                continue
            i0, i1, i2 = float(img[0, m]), float(img[1, m]), float(img[2, m])
            for c in range(ptr[m], ptr[m + 1]):
                if not _slab(i0, i1, i2, x0, x1, x2, c_lo[c, 0], c_lo[c, 1], c_lo[c, 2],
                             c_hi[c, 0], c_hi[c, 1], c_hi[c, 2]):
                    continue
                o = c_obs[c]
                if tri_ptr[o] == tri_ptr[o + 1]:
                    amp[p, m] = 0
                    break
                s0, s1, s2 = c_sign[c, 0], c_sign[c, 1], c_sign[c, 2]
                f0, f1, f2 = c_off[c, 0], c_off[c, 1], c_off[c, 2]
                if _triangles_hit(s0 * i0 + f0, s1 * i1 + f1, s2 * i2 + f2,
                                  s0 * x0 + f0, s1 * x1 + f1, s2 * x2 + f2,
                                  tri, tri_ptr[o], tri_ptr[o + 1]):
                    amp[p, m] = 0
                    break


#: Receivers per block of :func:`rays_obstacles_kernel`.
BLOCK = 64


@numba.njit(fastmath=True, cache=True, error_model="numpy")
def _occlude_block(x: np.ndarray, p0: int, img: np.ndarray, ptr: np.ndarray, c_lo: np.ndarray,
                   c_hi: np.ndarray, c_mesh: np.ndarray, c_obs: np.ndarray, c_sign: np.ndarray,
                   c_off: np.ndarray, tri_ptr: np.ndarray, tri: np.ndarray,
                   amp: np.ndarray) -> None:
    """:func:`occlude_images` for the float32 receivers p0 .. p0 + BLOCK, in SIMD lanes."""
    n_p = x.shape[0]
    n_m = ptr.size - 1
    one = np.float32(1.0)
    t_min0 = np.float32(EPS)
    t_max0 = np.float32(1.0 - EPS)
    big = np.float32(1e30)
    n = min(BLOCK, n_p - p0)
    xs0 = x[p0:p0 + n, 0].copy()  # contiguous lanes
    xs1 = x[p0:p0 + n, 1].copy()
    xs2 = x[p0:p0 + n, 2].copy()
    inv0 = np.empty(n, dtype=np.float32)
    inv1 = np.empty(n, dtype=np.float32)
    inv2 = np.empty(n, dtype=np.float32)
    blocked = np.empty(n, dtype=np.uint8)
    maybe = np.empty(n, dtype=np.uint8)
    b_lo0, b_hi0 = float(xs0.min()), float(xs0.max())  # the block's bounding box
    b_lo1, b_hi1 = float(xs1.min()), float(xs1.max())
    b_lo2, b_hi2 = float(xs2.min()), float(xs2.max())
    for m in range(n_m):
        c0, c1 = ptr[m], ptr[m + 1]
        if c0 == c1:
            continue
        i0, i1, i2 = img[0, m], img[1, m], img[2, m]
        fi0, fi1, fi2 = float(i0), float(i1), float(i2)
        for k in range(n):
            d0 = xs0[k] - i0
            d1 = xs1[k] - i1
            d2 = xs2[k] - i2
            # a zero component gives +-inf: the slab test below then needs the
            # start inside that slab, as it should
            inv0[k] = one / d0 if d0 != 0 else big
            inv1[k] = one / d1 if d1 != 0 else big
            inv2[k] = one / d2 if d2 != 0 else big
            blocked[k] = 0
        for c in range(c0, c1):
            # can any segment from the image into the block's box reach this copy?
            t_lo, t_hi = _interval(0.0, 1.0, b_lo0 - fi0, c_hi[c, 0] - fi0 + 1e-4)
            t_lo, t_hi = _interval(t_lo, t_hi, fi0 - b_hi0, fi0 - c_lo[c, 0] + 1e-4)
            t_lo, t_hi = _interval(t_lo, t_hi, b_lo1 - fi1, c_hi[c, 1] - fi1 + 1e-4)
            t_lo, t_hi = _interval(t_lo, t_hi, fi1 - b_hi1, fi1 - c_lo[c, 1] + 1e-4)
            t_lo, t_hi = _interval(t_lo, t_hi, b_lo2 - fi2, c_hi[c, 2] - fi2 + 1e-4)
            t_lo, t_hi = _interval(t_lo, t_hi, fi2 - b_hi2, fi2 - c_lo[c, 2] + 1e-4)
            if t_lo > t_hi:
                continue
            l0, l1, l2 = c_lo[c, 0] - i0, c_lo[c, 1] - i1, c_lo[c, 2] - i2
            h0, h1, h2 = c_hi[c, 0] - i0, c_hi[c, 1] - i1, c_hi[c, 2] - i2
            n_hit = 0
            for k in range(n):  # branch-free so that LLVM vectorises it
                ta = l0 * inv0[k]
                tb = h0 * inv0[k]
                tc = l1 * inv1[k]
                td = h1 * inv1[k]
                te = l2 * inv2[k]
                tf = h2 * inv2[k]
                a_in = ta if ta < tb else tb
                a_out = tb if ta < tb else ta
                b_in = tc if tc < td else td
                b_out = td if tc < td else tc
                c_in = te if te < tf else tf
                c_out = tf if te < tf else te
                t_in = a_in if a_in > b_in else b_in
                t_in = t_in if t_in > c_in else c_in
                t_in = t_in if t_in > t_min0 else t_min0
                t_out = a_out if a_out < b_out else b_out
                t_out = t_out if t_out < c_out else c_out
                t_out = t_out if t_out < t_max0 else t_max0
                hit = 1 if t_in < t_out else 0
                maybe[k] = hit
                n_hit += hit
            if n_hit == 0:
                continue
            if not c_mesh[c]:
                for k in range(n):
                    blocked[k] |= maybe[k]
                continue
            o = c_obs[c]
            s0, s1, s2 = c_sign[c, 0], c_sign[c, 1], c_sign[c, 2]
            f0, f1, f2 = c_off[c, 0], c_off[c, 1], c_off[c, 2]
            for k in range(n):
                if maybe[k] and not blocked[k]:
                    a0 = s0 * float(i0) + f0
                    a1 = s1 * float(i1) + f1
                    a2 = s2 * float(i2) + f2
                    if _triangles_hit(a0, a1, a2, s0 * float(xs0[k]) + f0,
                                      s1 * float(xs1[k]) + f1, s2 * float(xs2[k]) + f2, tri,
                                      tri_ptr[o], tri_ptr[o + 1]):
                        blocked[k] = 1
        for k in range(n):
            if blocked[k]:
                amp[p0 + k, m] = 0


@numba.njit(parallel=True, cache=True)
def validate_reflectors(
    x: np.ndarray,  # (P, 3) receivers
    source: np.ndarray,  # (3,) float64 base station
    img: np.ndarray,  # (3, M') sources; reflector r is column first + r
    first: int,
    normal: np.ndarray,  # (R, 3) float64 outward plane normals
    offset: np.ndarray,  # (R,) plane offsets: n . q = offset on the plane
    f_ptr: np.ndarray,  # (R + 1,) int64 triangles of face r
    f_tri: np.ndarray,  # (TF, 9) float64 the face's triangles
    lo: np.ndarray,  # (O, 3) obstacle bounds
    hi: np.ndarray,  # (O, 3)
    tri_ptr: np.ndarray,  # (O + 1,) int64
    tri: np.ndarray,  # (T, 9) float64
    amp: np.ndarray,  # (P, M') amplitudes, zeroed in place where invalid
) -> None:
    n_b = (x.shape[0] + BLOCK - 1) // BLOCK
    for b in numba.prange(n_b):
        _reflect_block(x, b * BLOCK, source, img, first, normal, offset, f_ptr, f_tri, lo, hi,
                       tri_ptr, tri, amp)


@numba.njit(cache=True)
def _reflect_block(x: np.ndarray, p0: int, source: np.ndarray, img: np.ndarray, first: int,
                   normal: np.ndarray, offset: np.ndarray, f_ptr: np.ndarray, f_tri: np.ndarray,
                   lo: np.ndarray, hi: np.ndarray, tri_ptr: np.ndarray, tri: np.ndarray,
                   amp: np.ndarray) -> None:
    """:func:`validate_reflectors` for the receivers p0 .. p0 + BLOCK."""
    n_r = offset.size
    s0, s1, s2 = source[0], source[1], source[2]
    p1 = min(x.shape[0], p0 + BLOCK)
    for r in range(n_r):
        n0, n1, n2 = normal[r, 0], normal[r, 1], normal[r, 2]
        # the block's box wholly behind the plane: no receiver of it sees this face
        h_max = -offset[r]
        for k, nk in enumerate((n0, n1, n2)):
            col_k = x[p0:p1, k]
            h_max += nk * float(col_k.max() if nk > 0 else col_k.min())
        if h_max <= 1e-9:
            for p in range(p0, p1):
                amp[p, first + r] = 0
            continue
        _reflector_lanes(x, p0, p1, r, first, s0, s1, s2, img, normal, offset, f_ptr, f_tri,
                         lo, hi, tri_ptr, tri, amp)


@numba.njit(cache=True)
def _reflector_lanes(x: np.ndarray, p0: int, p1: int, r: int, first: int, s0: float, s1: float,
                     s2: float, img: np.ndarray, normal: np.ndarray, offset: np.ndarray,
                     f_ptr: np.ndarray, f_tri: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                     tri_ptr: np.ndarray, tri: np.ndarray, amp: np.ndarray) -> None:
    n0, n1, n2 = normal[r, 0], normal[r, 1], normal[r, 2]
    col = first + r
    for p in range(p0, p1):
        x0, x1, x2 = float(x[p, 0]), float(x[p, 1]), float(x[p, 2])
        if amp[p, col] == 0:
            continue
        h_x = n0 * x0 + n1 * x1 + n2 * x2 - offset[r]
        i0, i1, i2 = float(img[0, col]), float(img[1, col]), float(img[2, col])
        h_i = offset[r] - (n0 * i0 + n1 * i1 + n2 * i2)  # the image is behind the plane
        ok = h_x > 1e-9 and h_i > 1e-9
        if ok:
            t = h_i / (h_i + h_x)
            q0 = i0 + t * (x0 - i0)
            q1 = i1 + t * (x1 - i1)
            q2 = i2 + t * (x2 - i2)
            ok = False
            for i in range(f_ptr[r], f_ptr[r + 1]):  # the point lies on the face
                inside = True
                for e in range(3):
                    a = 3 * e
                    b = 3 * ((e + 1) % 3)
                    u0 = f_tri[i, b] - f_tri[i, a]
                    u1 = f_tri[i, b + 1] - f_tri[i, a + 1]
                    u2 = f_tri[i, b + 2] - f_tri[i, a + 2]
                    w0 = q0 - f_tri[i, a]
                    w1 = q1 - f_tri[i, a + 1]
                    w2 = q2 - f_tri[i, a + 2]
                    cross = ((u1 * w2 - u2 * w1) * n0 + (u2 * w0 - u0 * w2) * n1
                             + (u0 * w1 - u1 * w0) * n2)
                    if cross < -1e-12:
                        inside = False
                        break
                if inside:
                    ok = True
                    break
            if ok:
                ok = not (_segment_blocked(s0, s1, s2, q0, q1, q2, lo, hi, tri_ptr, tri)
                          or _segment_blocked(q0, q1, q2, x0, x1, x2, lo, hi, tri_ptr, tri))
        if not ok:
            amp[p, col] = 0


@numba.njit(parallel=True, fastmath=True, cache=True, error_model="numpy")
def rays_obstacles_kernel(
    x: np.ndarray, v: np.ndarray, img: np.ndarray, axes: np.ndarray, gamma: np.ndarray,
    tx_poly: np.ndarray, rx_poly: np.ndarray, beta: np.float32, max_distance: np.float32,
    dist: np.ndarray, amp: np.ndarray,  # the arguments of rays_kernel
    ptr: np.ndarray, c_lo: np.ndarray, c_hi: np.ndarray, c_mesh: np.ndarray, c_obs: np.ndarray,
    c_sign: np.ndarray, c_off: np.ndarray,  # of occlude_images (float32 boxes, mesh flags)
    source: np.ndarray, normal: np.ndarray, offset: np.ndarray, f_ptr: np.ndarray,
    f_tri: np.ndarray, lo: np.ndarray, hi: np.ndarray, tri_ptr: np.ndarray,
    tri: np.ndarray,  # of validate_reflectors
) -> None:
    """The ray kernel, the occlusion and the reflector checks fused: one parallel pass.

    Per block of :data:`BLOCK` receivers: their rays (as
    :func:`~workbench.physics._kernels.rays_kernel`), then the blocked wall
    images zeroed, then the invalid obstacle reflections (columns from
    ``ptr.size - 1`` on). One parallel region instead of three keeps the
    threads' start-up and join (costly on a loaded machine) to one.
    """
    n_b = (x.shape[0] + BLOCK - 1) // BLOCK
    first = ptr.size - 1
    for b in numba.prange(n_b):
        p0 = b * BLOCK
        p1 = min(x.shape[0], p0 + BLOCK)
        for p in range(p0, p1):
            ray_row(x, v, p, img, axes, gamma, tx_poly, rx_poly, beta, max_distance, dist, amp)
        _occlude_block(x, p0, img, ptr, c_lo, c_hi, c_mesh, c_obs, c_sign, c_off, tri_ptr, tri,
                       amp)
        if offset.size:
            _reflect_block(x, p0, source, img, first, normal, offset, f_ptr, f_tri, lo, hi,
                           tri_ptr, tri, amp)
