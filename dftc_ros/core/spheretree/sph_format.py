"""Read and write the sphere-tree toolkit's ``.sph`` files (Bradshaw's spheretree toolkit).

Layout: the first line is ``levels branch``; then one ``x y z r occupancy`` row per node of
the *complete* ``branch``-ary tree of ``levels`` levels, breadth-first, so the children of node
``i`` are rows ``i * branch + 1 .. i * branch + branch``. A negative radius marks an empty
slot. Any text after the rows (the toolkit prints its options and evaluation there) is kept as
the trailer. Coordinates are in the model's own units (here metres).
"""

from pathlib import Path
from typing import NamedTuple, Union

from dftc_ros.core.errors import DftcError
from dftc_ros.core.spheretree.layout import SphereTree, tree_from_levels
import numpy as np


class SphFile(NamedTuple):
    """Contents of a ``.sph`` file.

    levels: levels of the complete tree (root level included). branch: branching factor.
    centers: (N, 3) float64; radii: (N,) float64 (negative = empty slot); occupancy: (N,)
    float64; N = (branch**levels - 1) / (branch - 1). trailer: text after the rows.
    """

    levels: int
    branch: int
    centers: np.ndarray
    radii: np.ndarray
    occupancy: np.ndarray
    trailer: str


def slot_count(levels: int, branch: int) -> int:
    """Rows of a complete tree: 1 + branch + ... + branch**(levels - 1)."""
    return sum(branch ** k for k in range(levels))


def read_sph(path: Union[str, Path]) -> SphFile:
    """Parse a ``.sph`` file; raises DftcError naming the file and line on malformed input."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except OSError as error:
        raise DftcError(f'{path}: cannot read sphere tree: {error}') from None
    if not lines:
        raise DftcError(f'{path}: empty file, expected a "levels branch" first line')
    head = lines[0].split()
    try:
        levels, branch = int(head[0]), int(head[1])
    except (IndexError, ValueError):
        raise DftcError(f'{path}: line 1: expected "levels branch", got {lines[0]!r}') from None
    if not 1 <= levels <= 12 or not 2 <= branch <= 64:
        raise DftcError(f'{path}: line 1: levels {levels} must be in [1, 12] and branch '
                        f'{branch} in [2, 64]')
    n = slot_count(levels, branch)
    if len(lines) < n + 1:
        raise DftcError(f'{path}: {len(lines) - 1} rows after the header, expected {n} '
                        f'for {levels} levels of branch {branch}')
    rows = np.empty((n, 5))
    for i in range(n):
        parts = lines[i + 1].split()
        try:
            values = [float(v) for v in parts[:5]]
        except ValueError:
            values = []
        if len(values) < 4:
            raise DftcError(f'{path}: line {i + 2}: expected "x y z r occupancy", '
                            f'got {lines[i + 1]!r}')
        if len(values) == 4:
            values.append(1.0)
        rows[i] = values
    if not np.all(np.isfinite(rows)):
        raise DftcError(f'{path}: non-finite number in the sphere rows')
    trailer = '\n'.join(lines[n + 1:]).strip('\n')
    return SphFile(levels, branch, rows[:, :3].copy(), rows[:, 3].copy(), rows[:, 4].copy(),
                   trailer)


def sph_to_tree(sph: SphFile) -> SphereTree:
    """Convert the non-empty nodes of a ``.sph`` to a :class:`SphereTree` (no associations).

    Slots with radius <= 0 are empty (the toolkit itself writes -1 and treats r = 0 as no
    sphere). A node whose child slots are all empty becomes a leaf; an occupied slot under an
    empty parent is ignored (it cannot be reached).
    """
    b = sph.branch
    centers, radii, parents = [], [], []
    current = [0] if sph.radii[0] > 0 else []
    if not current:
        raise DftcError('sphere tree has an empty root')
    for level in range(sph.levels):
        centers.append(sph.centers[current])
        radii.append(sph.radii[current])
        if level == 0:
            parents.append(np.full(1, -1))
        if level + 1 == sph.levels:
            break
        nxt, par = [], []
        for position, slot in enumerate(current):
            for k in range(b):
                child = slot * b + 1 + k
                if sph.radii[child] > 0:
                    nxt.append(child)
                    par.append(position)
        if not nxt:
            break
        parents.append(np.asarray(par))
        current = nxt
    return tree_from_levels(centers, radii, parents)


def tree_to_sph(tree: SphereTree, branch: int, trailer: str = '') -> SphFile:
    """Place a tree into the complete ``branch``-ary slot layout of a ``.sph`` file."""
    if tree.child_count.size and int(tree.child_count.max()) > branch:
        raise DftcError(f'a sphere has {int(tree.child_count.max())} children, more than the '
                        f'branch {branch} of the .sph layout')
    levels = tree.depth + 1
    n = slot_count(levels, branch)
    centers = np.zeros((n, 3))
    radii = np.full(n, -1.0)
    occupancy = np.zeros(n)
    slot = np.full(tree.sphere_count, -1, dtype=np.int64)
    slot[0] = 0
    for i in range(tree.sphere_count):  # breadth-first: parents come before children
        s = slot[i]
        centers[s] = tree.rest_centers[i]
        radii[s] = tree.rest_radii[i]
        occupancy[s] = 1.0
        first = tree.first_child[i]
        for k in range(tree.child_count[i]):
            slot[first + k] = s * branch + 1 + k
    return SphFile(levels, branch, centers, radii, occupancy, trailer)


def write_sph(path: Union[str, Path], sph: SphFile) -> None:
    """Write a ``.sph`` file (empty slots as ``0 0 0 -1 0``)."""
    out = [f'{sph.levels} {sph.branch}']
    for c, r, o in zip(sph.centers, sph.radii, sph.occupancy):
        if r < 0:
            out.append('0 0 0 -1 0')
        else:
            out.append(f'{c[0]:.10g} {c[1]:.10g} {c[2]:.10g} {r:.10g} {o:.6g}')
    text = '\n'.join(out) + '\n'
    if sph.trailer:
        text += '\n\n' + sph.trailer.strip('\n') + '\n'
    Path(path).write_text(text)
