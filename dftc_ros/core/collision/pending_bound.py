"""How deep the leaves beneath an untested (PAIRLIST) sphere pair could penetrate, at most.

After an interrupt the paper counts every PAIRLIST pair as colliding and pushes with its own
overlap. A root pair overlaps long before the objects touch (the root spheres bound whole
objects), so that gives phantom contacts of newtons. Here a pending pair (s_a, s_b) pushes with
at most what a refined answer could give: every leaf pair (u beneath s_a, v beneath s_b) has

    depth(u, v) = r_u + r_v - |O_v - O_u|  <=  r_u + r_v - n.(O_v - O_u)
                <=  h_a(n) + h_b(-n) - |O_b - O_a|

with n the unit direction from O_a to O_b and h_s(n) = max over the leaves u beneath s of
n.(O_u - O_s) + r_u, the support of s's leaves along n (exact, from the current leaf spheres,
so it also holds for wrapped trees whose leaves stick out of their parents); and, as
depth(u, v) <= r_u + r_v, never more than the two largest leaf radii beneath s_a and s_b: a
root pair pushes at most like one leaf pair. The bound is <= 0 when the leaves of the two
sides are separated along the centre line: objects that do not touch there get no force from
a starved traversal. A pending leaf pair's bound is its own overlap. The cost is one pass
over the leaves beneath each sphere (``TreeSet.packed``:
``leaf_order[leaf_start[s]:leaf_stop[s]]``), so deep pending pairs are cheap and root pairs
cost one pass over the trees' leaves.
"""

from numba import njit


@njit(cache=True, nogil=True, inline='always')
def leaf_support(s, nx, ny, nz, centers, radii, leaf_order, leaf_start, leaf_stop):
    """Return (max over the leaves u beneath s of n.(O_u - O_s) + r_u, max r_u), metres."""
    ox = centers[s, 0]
    oy = centers[s, 1]
    oz = centers[s, 2]
    best = -1e300
    largest = 0.0
    for k in range(leaf_start[s], leaf_stop[s]):
        u = leaf_order[k]
        r = radii[u]
        h = (nx * (centers[u, 0] - ox) + ny * (centers[u, 1] - oy)
             + nz * (centers[u, 2] - oz) + r)
        if h > best:
            best = h
        if r > largest:
            largest = r
    return best, largest


@njit(cache=True, nogil=True)
def pending_depth_bound(a, b, nx, ny, nz, distance, centers, radii, leaf_order, leaf_start,
                        leaf_stop):
    """Return the deepest any leaf pair beneath (a, b) could penetrate, metres (may be < 0).

    a, b: global spheres; (nx, ny, nz): unit direction from a's centre to b's; distance:
    |O_b - O_a|, metres.
    """
    h_a, r_a = leaf_support(a, nx, ny, nz, centers, radii, leaf_order, leaf_start, leaf_stop)
    h_b, r_b = leaf_support(b, -nx, -ny, -nz, centers, radii, leaf_order, leaf_start,
                            leaf_stop)
    return min(h_a + h_b - distance, r_a + r_b)
