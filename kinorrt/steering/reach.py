"""Primitives of the certified tf search's reaches (`kinorrt.steering.walk`): norms, growth
levels and the first root of a cubic lower bound (the same steps as the generated C)."""
from __future__ import annotations

import math

FALSI_REACH = 12   # Illinois steps of a reach (codegen/walk.py emits the same count)
REACH_TOL = 1e-1   # ... until the bracket is this narrow (relative; the same in C)
REACH_FTOL = 0.1   # ... or the bound at the lower end within this fraction of a0 (as C)


def _norm(v) -> float:
    return math.sqrt(sum(x * x for x in v))


def _level(h: float, kmin: int, nt: int) -> int:
    """Smallest k with 2^(k + kmin) >= h (clamped to the table)."""
    if not h > 0:
        return 0
    m, e = math.frexp(h)          # h = m 2^e, 0.5 <= m < 1
    k = (e - 1 if m == 0.5 else e) - kmin
    return min(max(k, 0), nt - 1)


def _cubic_reach(a0, a1, a2, a3, h):
    """Largest s in [0, h] with a0 + a1 x + a2 x^2 - a3 x^3 > 0 on [0, s] (a0 > 0, a3 >= 0);
    monotone pieces between the critical points, Illinois false position inside the first
    that ends non-positive (its lower end keeps f > 0: f is monotone on the piece)."""
    f = lambda x: a0 + x * (a1 + x * (a2 - x * a3))
    ends = []
    if a3 > 0:
        disc = a2 * a2 + 3.0 * a3 * a1
        if disc > 0:
            # the critical points (a2 -+ r) / (3 a3) without cancellation: the one of a2's
            # sign directly, the other from their product -a1 / (3 a3) (with a3 tiny, a2 - r
            # rounds to 0 where the point is -a1 / (2 a2))
            r = math.sqrt(disc)
            if a2 >= 0:
                x, y = -a1 / (a2 + r), (a2 + r) / (3.0 * a3)
            else:
                x, y = (a2 - r) / (3.0 * a3), -a1 / (a2 - r)
            if y < x:
                x, y = y, x
            for x in (x, y):
                if 0 < x < h:
                    ends.append(x)
    elif a2 != 0:
        x = -a1 / (2.0 * a2)
        if 0 < x < h:
            ends.append(x)
    ends.append(h)
    lo = 0.0
    for e in ends:
        fh = f(e)
        if not fh > 0:
            # Illinois false position on the monotone piece [lo, hi]: lo keeps f > 0
            hi, fl, side = e, f(lo), 0
            if not fh == fh:
                fh = -1.0
            # first points (false position alone moves slowly from a bracket whose ends
            # differ by orders of magnitude): the quadratic part's first root (above the
            # cubic's: the cubic term is negative), then a Newton step from the upper end
            disc = a1 * a1 - 4.0 * a0 * a2
            r = -a1 + math.sqrt(disc) if disc >= 0 else 0.0
            x = 2.0 * a0 / r if r > 0 else hi
            for _ in range(2):
                if lo < x < hi:
                    fm = f(x)
                    if fm > 0:
                        lo, fl = x, fm
                    else:
                        hi, fh = x, (fm if fm == fm else -1.0)
                r = a1 + hi * (2.0 * a2 - 3.0 * a3 * hi)
                x = hi - fh / r if r < 0 else 0.5 * (lo + hi)
            for _ in range(FALSI_REACH):
                if hi - lo <= REACH_TOL * hi or fl <= REACH_FTOL * a0:
                    break
                mid = (lo * fh - hi * fl) / (fh - fl)
                if not lo < mid < hi:
                    mid = 0.5 * (lo + hi)
                fm = f(mid)
                if fm > 0:
                    lo, fl = mid, fm
                    if side == 1:
                        fh *= 0.5
                    side = 1
                else:
                    hi, fh = mid, (fm if fm == fm else -1.0)
                    if side == -1:
                        fl *= 0.5
                    side = -1
            return lo
        lo = e
    return h


def _reach_over(r, a0, a1, a2, a3, h):
    """max(r, _cubic_reach(a0, a1, a2, a3, h)), without the root when it cannot exceed r: when
    r >= h, or when the cubic is not positive at r > 0 (its first root is then at most r)."""
    if r >= h or (r > 0 and not a0 + r * (a1 + r * (a2 - r * a3)) > 0):
        return r
    s = _cubic_reach(a0, a1, a2, a3, h)
    return s if s > r else r


def scan_levels(need: float, kmin: int, nt: int, fn, r: float = 0.0) -> float:
    """The largest reach (at most need) over the growth levels, fn(k, h, r) being the reach
    with the growth table's level k over h = min(2^(k + kmin), need), or any value <= r when
    it cannot exceed the reach found r, or a negative value when no level from k down reaches
    further than r: the levels from need's down while a level's h exceeds r (a level gives at
    most its h; N grows with h). (Quarter-octave sublevels from the tables' products,
    N(a + c) <= N(a) N(c), were measured in session 12: no gain, the frame's growth being
    polynomial, e.g. the cart-pole's N0b(h) ~ h, where the product is far above the next
    level's N.)"""
    k = _level(need, kmin, nt)
    while k >= 0:
        h = min(math.ldexp(1.0, k + kmin), need)
        if h <= r:
            break
        v = fn(k, h, r)
        if v < 0:
            break
        r = max(r, v)
        k -= 1
    return r
