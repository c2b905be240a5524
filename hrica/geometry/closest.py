r"""Closest points of a segment to a point, a segment and a box: the closed forms.

Each function returns the closest pair ``(x0, x1, x2, y0, y1, y2)`` — x on the segment a–b,
y on the other body — and δ = ‖x − y‖ is their distance [m]. A sphere of radius R around a
point, a capsule around a segment, are δ − R away (the witness moved out by R along
n = (x − y)/δ). They take and return plain floats and 3-vectors (or (3, 4) poses) only, so
the very same functions run in the interpreter and compiled by Numba
(:mod:`hrica.avoidance.primitive_pairs`); Coal's distances are the reference they are tested
against.

- point: x(t) = a + t (b − a), t = clamp((p − a)ᵀ(b − a) / ‖b − a‖², 0, 1);
- segment: the clamped two-step solution of Ericson, *Real-Time Collision Detection*, 2005,
  §5.1.9 (degenerate segments included);
- box (pose H = [R | c], half extents h): in the box frame the squared distance
  f(t) = Σ_i dist(a′_i + t d′_i, [−h_i, h_i])² is a convex piecewise quadratic in t, with
  breakpoints where a coordinate crosses a face; the piece holding the minimiser is found from
  the sign of f′ at the breakpoints (no sorting) and minimised in closed form (0 when the
  segment meets the box: then x = y).
"""

from __future__ import annotations

import math

__all__ = [
    "closest_segment_box",
    "closest_segment_point",
    "closest_segment_segment",
    "distance_of",
]


def _clamp01(t: float) -> float:
    return 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)


def closest_segment_point(a, b, p):
    """Closest points of the segment a–b and the point p: (x, p) as six floats."""
    d0, d1, d2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    den = d0 * d0 + d1 * d1 + d2 * d2
    t = 0.0
    if den > 0.0:
        t = _clamp01(((p[0] - a[0]) * d0 + (p[1] - a[1]) * d1 + (p[2] - a[2]) * d2) / den)
    return a[0] + t * d0, a[1] + t * d1, a[2] + t * d2, p[0], p[1], p[2]


def closest_segment_segment(a, b, c, d):
    """Closest points of the segments a–b and c–d: (x on a–b, y on c–d) as six floats."""
    u0, u1, u2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    v0, v1, v2 = d[0] - c[0], d[1] - c[1], d[2] - c[2]
    r0, r1, r2 = a[0] - c[0], a[1] - c[1], a[2] - c[2]
    aa = u0 * u0 + u1 * u1 + u2 * u2
    ee = v0 * v0 + v1 * v1 + v2 * v2
    ff = v0 * r0 + v1 * r1 + v2 * r2
    s = 0.0
    t = 0.0
    if aa <= 0.0 and ee <= 0.0:
        pass
    elif aa <= 0.0:
        t = _clamp01(ff / ee)
    else:
        cc = u0 * r0 + u1 * r1 + u2 * r2
        if ee <= 0.0:
            s = _clamp01(-cc / aa)
        else:
            bb = u0 * v0 + u1 * v1 + u2 * v2
            den = aa * ee - bb * bb
            s = _clamp01((bb * ff - cc * ee) / den) if den > 0.0 else 0.0
            t = (bb * s + ff) / ee
            if t < 0.0:
                t = 0.0
                s = _clamp01(-cc / aa)
            elif t > 1.0:
                t = 1.0
                s = _clamp01((bb - cc) / aa)
    return (
        a[0] + s * u0, a[1] + s * u1, a[2] + s * u2,
        c[0] + t * v0, c[1] + t * v1, c[2] + t * v2,
    )  # fmt: skip


def _slope(t, A0, A1, A2, D0, D1, D2, h0, h1, h2):
    """½ f′(t) of f(t) = Σ_i dist(A_i + t D_i, [−h_i, h_i])² (continuous, non-decreasing)."""
    s = 0.0
    for Ai, Di, hi in ((A0, D0, h0), (A1, D1, h1), (A2, D2, h2)):
        x = Ai + t * Di
        if x > hi:
            s += Di * (x - hi)
        elif x < -hi:
            s += Di * (x + hi)
    return s


def closest_segment_box(a, b, H, h):
    """Closest points of the segment a–b and the box of pose ``H`` ((3, 4) numpy array:
    rotation R and centre c) and half extents ``h``: (x on a–b, y in the box) as six floats;
    x = y when the segment meets the box.

    f is convex with a continuous, non-decreasing slope f′; between two consecutive breakpoints
    (where a coordinate crosses a face) it is one quadratic. The minimiser t* is 0 if
    f′(0) ≥ 0, 1 if f′(1) ≤ 0, else it lies on the piece right of the last breakpoint
    t_l with f′(t_l) < 0, where f′(t) = Σ_active D_i (A_i + t D_i ∓ h_i) = 0 is solved for t.
    """
    # the segment in the box frame: a′ = Rᵀ(a − c), d′ = Rᵀ(b − a)
    q0, q1, q2 = a[0] - H[0, 3], a[1] - H[1, 3], a[2] - H[2, 3]
    w0, w1, w2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    A0 = H[0, 0] * q0 + H[1, 0] * q1 + H[2, 0] * q2
    A1 = H[0, 1] * q0 + H[1, 1] * q1 + H[2, 1] * q2
    A2 = H[0, 2] * q0 + H[1, 2] * q1 + H[2, 2] * q2
    D0 = H[0, 0] * w0 + H[1, 0] * w1 + H[2, 0] * w2
    D1 = H[0, 1] * w0 + H[1, 1] * w1 + H[2, 1] * w2
    D2 = H[0, 2] * w0 + H[1, 2] * w1 + H[2, 2] * w2
    h0, h1, h2 = h[0], h[1], h[2]
    if _slope(0.0, A0, A1, A2, D0, D1, D2, h0, h1, h2) >= 0.0:
        t = 0.0
    elif _slope(1.0, A0, A1, A2, D0, D1, D2, h0, h1, h2) <= 0.0:
        t = 1.0
    else:
        # t_l: the last breakpoint (or 0) with f′ < 0; t_r: the next breakpoint (or 1)
        t_l, t_r = 0.0, 1.0
        for Ai, Di, hi in ((A0, D0, h0), (A1, D1, h1), (A2, D2, h2)):
            if Di != 0.0:
                for bound in (-hi, hi):
                    tk = (bound - Ai) / Di
                    if t_l < tk < t_r:
                        if _slope(tk, A0, A1, A2, D0, D1, D2, h0, h1, h2) < 0.0:
                            t_l = tk
                        else:
                            t_r = tk
        # on (t_l, t_r) the active faces are fixed: f′ = qa t + qb
        tm = 0.5 * (t_l + t_r)
        qa = 0.0
        qb = 0.0
        for Ai, Di, hi in ((A0, D0, h0), (A1, D1, h1), (A2, D2, h2)):
            x = Ai + tm * Di
            if x > hi:
                qa += Di * Di
                qb += (Ai - hi) * Di
            elif x < -hi:
                qa += Di * Di
                qb += (Ai + hi) * Di
        t = t_r if qa <= 0.0 else min(max(-qb / qa, t_l), t_r)
    x0, x1, x2 = a[0] + t * w0, a[1] + t * w1, a[2] + t * w2
    # the closest box point: the box-frame point clamped to [−h, h], back to the base frame
    u0, u1, u2 = A0 + t * D0, A1 + t * D1, A2 + t * D2
    p0, p1, p2 = min(max(u0, -h0), h0), min(max(u1, -h1), h1), min(max(u2, -h2), h2)
    if p0 == u0 and p1 == u1 and p2 == u2:  # the segment meets the box
        return x0, x1, x2, x0, x1, x2
    y0 = H[0, 0] * p0 + H[0, 1] * p1 + H[0, 2] * p2 + H[0, 3]
    y1 = H[1, 0] * p0 + H[1, 1] * p1 + H[1, 2] * p2 + H[1, 3]
    y2 = H[2, 0] * p0 + H[2, 1] * p1 + H[2, 2] * p2 + H[2, 3]
    return x0, x1, x2, y0, y1, y2


def distance_of(x0, x1, x2, y0, y1, y2) -> float:
    """δ = ‖x − y‖ of a closest pair [m]."""
    return math.sqrt((x0 - y0) ** 2 + (x1 - y1) ** 2 + (x2 - y2) ** 2)
