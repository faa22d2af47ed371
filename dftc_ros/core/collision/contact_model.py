"""Penalty stiffness and damping per object pair, and a held force stable for any of them.

The collision half answers once per cycle and the physics half holds those forces constant
over the whole cycle ``dt`` (explicit coupling), whatever substeps the FEM takes inside it.
For one contact, penetration x and approach rate u on a mass m, a held force f gives the
per-cycle map ``u' = u - f dt / m``, ``x' = x + u dt - f dt^2 / (2 m)``. A plain penalty
``f = k x + c u`` makes its determinant ``1 + k dt^2 / (2 m) - c dt / m``: it gains energy unless
``c > k dt / 2`` and it is unstable once ``k dt^2 / m >= 4`` or ``c dt / m >= 2``, whatever the
damping; shared vertices made even ``0.1 m / dt^2`` gain energy, so an explicit ceiling held
light contacts far below the material (a mm-scale torus on a puck: 12.7 N/m of 336, it fell
through the rim).

The loop can therefore stop holding the forces on FEM bodies (opt-in: core.world
.Simulation.substep_contact, the nodes' contact_springs / substep_contact): it hands the
same contacts to the physics as per-vertex springs (collision.contact_springs, carried by
scene_forces) that every explicit substep re-evaluates implicitly on the vertex mass
(physics.vertex_contact), so a light contact carries the material's k, and what is
reported is the force that acted. Without it the held force below is what acts and what
the answer's forces, scene_forces and the wrenches say, so the warnings below hold.

So each contact takes the backward-Euler force of its spring and damper on its own mass over
the cycle: the force that holds at the end of the cycle it is held over, with ``u' = u - f dt / m``
and ``x' = x + u' dt``, i.e. ``f = k x' + c u'``:

    f = (k x + (k dt + c) u) / D,    D = 1 + (k dt^2 + c dt) / m,    clipped at >= 0.

In the map's terms (a = k dt^2 / m, b = c dt / m) the force is ``K x + G u`` with
``K dt^2 / m = a / D`` and ``G dt / m = (a + b) / D``; its determinant is
``(1 + a / 2) / (1 + a + b) < 1`` and its trace ``1 + (1 - a / 2) / D`` lies within
``(-(1 + det), 1 + det)`` for every a > 0, b >= 0 (Jury): stable and dissipative for any
stiffness and damping, the effective damping ``G dt / m < 1`` never overshoots, and the static
stiffness ``K = k / D`` approaches k for heavy contacts and saturates at ``m / dt^2`` for light
ones (what one cycle can carry; the penetration then settles where ``K x`` carries the load).
That saturation is a limit of a force held over the cycle, not of the formula: with MASS_SHARE
below, the torus above still holds only ~10 N/m per lightest contact and still falls through
the rim at 1 ms (it rests for 0.12 s at 0.2 ms with 3000 N/m, then slides off the rim
sideways); an explicit 3000 N/m no longer throws it or the puck (test_held_contact).
For heavy contacts (a << 1) it is the plain penalty with ``k dt`` more damping. Between two
immovable sides (m = inf) it is the plain penalty ``k x + c u`` (the force moves nothing).

``m`` is the mass a contact's force acts on, per contact in the response kernel
(:func:`contact_limits`), from the masses of the two spheres' V_i. The simulation loop spreads
each sphere's force over its coarse vertices V_i by vertex mass (response.mass_weights), so
every vertex of V_i gets the same acceleration, as if V_i were one mass ``sum(m_v)``. (The
paper's even split would fling V_i's lightest vertex as if the set weighed
``|V_i| * min(m_v)``: 30-40x less on a bunny coarse model with sliver tets.) A sphere's side
weighs its V_i (deformable body), a quarter of the body's mass (rigid: a contact at the rim
also turns it) or infinity (kinematic and static); the two sides combine like a reduced mass,
counted at MASS_SHARE of it (overlapping V_i share vertices).

``stiffness: auto`` (the default) derives the stiffness from the materials and the sphere sizes:
a Hertz / flat-punch estimate ``k_body = PUNCH E* r*`` with ``1/E* = sum (1 - nu^2) / E`` over
the deformable sides (kinematic, static and rigid bodies count as rigid) and ``r*`` the
effective radius of the two trees' median leaf spheres is how stiff the *bodies* are against
one sphere pair. When a side is an FEM body its mesh already supplies that compliance, so the
penalty spring only has to keep the spheres from sinking into each other: it acts in series
with the body, and a spring of ``k_body`` left a third of the force (tool_press: 2.5 N held
against the 8.0 N of Hertz for its 1 cm capsule 1.9 cm deep in the E 2e4 Pa block). Such a
pair takes ``SERIES_FACTOR k_body``; a pair of two rigid kinds takes ``k_body`` itself
(nothing else is compliant). SERIES_FACTOR is measured, not derived (see its comment), and
tested against Hertz in test_world. The estimate scales with the object's size like its own
FEM (E r against rho r^3 / dt^2), so the default carries over from 1 cm to 1 m objects.
``damping: auto`` is ``max(DISSIPATION k dt, 2 ZETA sqrt(k m))`` per contact (m its real mass).
A number for either is used as given (an explicit override), through the same held force; the
warnings below say when the lightest contacts hold much less than the stiffness asked.
"""

import math
from typing import List, NamedTuple, Optional, Sequence, Tuple

import numpy as np

#: Flat-punch factor: a patch of radius a pressed d into an elastic half-space takes 2 a E* d.
PUNCH = 2.0
#: How much stiffer than the body's own punch stiffness the penalty spring of a pair with an
#: FEM side is (in series with the body). Measured on tool_press with contact auto (held
#: force at 1.5-1.6 s against Hertz 8.0 N): 4 holds 4.7 N, 5 holds 5.6 N (0.71x, peak 6.2 N),
#: 6 holds 6.2 N but 1 m blobs gained 3.6 % energy in contact, 8 holds 7.2-7.7 N and 1 m blobs
#: gained 42 % (the coarse tets are themselves stiffer than the continuum: a near-rigid
#: penalty over-shoots Hertz).
SERIES_FACTOR = 5.0
#: Share of the reduced V_i mass the held force counts on. Counting less than the real mass
#: keeps every bound of the module docstring (the real map is only more damped), but more
#: than 2x the real mass can ring. Overlapping V_i add up on shared vertices (on lattice
#: models a vertex sits in up to 17 leaf V_i) and the heuristic sphere update is not
#: conservative: 1 cm lattice blobs (test_world) left with a restitution of 1.24 (+64 %
#: energy) at 1, 0.99 (+7 %) at 0.25, 0.90 (-12 %, never above the start) at 0.1.
MASS_SHARE = 0.1
#: Damping floor as a multiple of k dt. The held force's own effective damping is
#: (k dt + c) / D against a static stiffness k / D: a floor of 3 k dt keeps it at 4 x
#: (static stiffness) x dt, the margin the explicit force needed (two blobs gained 6 % at
#: 1 k dt, 1 cm blobs 7 % at 2 k dt and none at 4). A floor that faded for light contacts
#: (3 k dt / (1 + k dt^2 / m)) let 1 cm lattice blobs leave with 2.4x their energy.
DISSIPATION = 3.0
#: Damping ratio asked of the contact oscillator of one V_i pair.
ZETA = 0.3
#: Share of a rigid body's mass a contact at its rim moves (rotation included).
RIGID_SHARE = 0.25


class PairContact(NamedTuple):
    """Penalty parameters of one scene pair (a, b) and how they were chosen.

    stiffness N/m, damping N s/m: the values on the pair's lightest V_i pair (auto) or the
    scene's; stiffness_source / damping_source: 'auto' or 'scene'. material_stiffness: the
    Hertz-like estimate, N/m (what auto asks of every V_i pair). held_stiffness: the static
    stiffness ``k / D`` of the held force (module docstring) on the lightest V_i pair, N/m.
    mass: the reduced mass the held force counts on that pair, kg (inf between two immovable
    sides).
    """

    pair: Tuple[int, int]
    stiffness: float
    damping: float
    stiffness_source: str
    damping_source: str
    material_stiffness: float
    held_stiffness: float
    mass: float


def auto_damping(stiffness: float, mass: float, dt: float) -> float:
    """Return ``damping: auto`` (N s/m) of a contact of stiffness N/m on a real mass, kg."""
    low = DISSIPATION * stiffness * dt
    return max(low, 2.0 * ZETA * math.sqrt(stiffness * mass)) if math.isfinite(mass) else low


def held_stiffness(stiffness: float, damping: float, mass: float, dt: float) -> float:
    """Return the static stiffness (N/m) of the held force of one contact on ``mass`` kg."""
    if not math.isfinite(mass):
        return stiffness
    return stiffness / (1.0 + (stiffness * dt + damping) * dt / mass)


def sphere_set_masses(tree, vertex_masses: np.ndarray) -> np.ndarray:
    """(S,) kg: the mass of every sphere's V_i (sum of its vertex masses)."""
    start = np.asarray(tree.assoc_start, dtype=np.int64)
    return np.add.reduceat(vertex_masses[tree.assoc_vertices], start[:-1])


def lumped_vertex_masses(vertices: np.ndarray, tets: np.ndarray, density: float) -> np.ndarray:
    """(M,) kg: each tet gives density * volume / 4 to its four vertices (as the FEM does)."""
    p = vertices[tets]
    volumes = np.abs(np.einsum('ij,ij->i', np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]),
                               p[:, 3] - p[:, 0])) / 6.0
    masses = np.zeros(vertices.shape[0])
    np.add.at(masses, tets.ravel(), np.repeat(density * volumes / 4.0, 4))
    return masses


def side_mass(dynamics: str, tree, vertices: np.ndarray, tets: np.ndarray,
              density: float) -> float:
    """Mass (kg) one contact's force moves on this object (inf when it cannot move)."""
    if dynamics in ('kinematic', 'static'):
        return math.inf
    masses = lumped_vertex_masses(vertices, tets, density)
    if dynamics == 'rigid':
        return RIGID_SHARE * float(masses.sum())
    return float(sphere_set_masses(tree, masses).min())


def compliance(dynamics: str, material) -> float:
    """(1 - nu^2) / E, 1/Pa, of a deformable body; 0 for the rigid kinds."""
    if dynamics != 'fem':
        return 0.0
    return (1.0 - material.poisson_ratio ** 2) / material.youngs_modulus


def leaf_radius(tree) -> float:
    """Median radius (m) of the tree's leaf spheres."""
    leaves = np.asarray(tree.child_count) == 0
    return float(np.median(np.asarray(tree.rest_radii)[leaves]))


def pair_contact(pair, dynamics: Sequence[str], materials: Sequence, trees: Sequence,
                 masses: Sequence[float], dt: float, stiffness, damping) -> PairContact:
    """Choose the penalty parameters of scene pair ``(a, b)`` (see the module docstring).

    dynamics, materials, trees, masses: per scene object ('fem'/'rigid'/'kinematic'/'static',
    Material, SphereTree, :func:`side_mass`). stiffness, damping: 'auto' or N/m, N s/m.
    """
    a, b = pair
    soft = compliance(dynamics[a], materials[a]) + compliance(dynamics[b], materials[b])
    if soft == 0.0:  # two rigid sides: the stiffer material decides
        soft = min((1.0 - m.poisson_ratio ** 2) / m.youngs_modulus
                   for m in (materials[a], materials[b]))
    ra, rb = leaf_radius(trees[a]), leaf_radius(trees[b])
    material_k = PUNCH * (ra * rb / (ra + rb)) / soft
    if 'fem' in (dynamics[a], dynamics[b]):
        material_k *= SERIES_FACTOR  # the FEM body supplies the compliance itself
    inverse = sum(0.0 if dynamics[o] in ('kinematic', 'static') or math.isinf(masses[o])
                  else 1.0 / masses[o] for o in (a, b))
    mass = math.inf if inverse == 0.0 else MASS_SHARE / inverse
    k = material_k if stiffness == 'auto' else float(stiffness)
    c = auto_damping(k, mass / MASS_SHARE, dt) if damping == 'auto' else float(damping)
    return PairContact((int(a), int(b)), float(k), float(c),
                       'auto' if stiffness == 'auto' else 'scene',
                       'auto' if damping == 'auto' else 'scene',
                       float(material_k), float(held_stiffness(k, c, mass, dt)), float(mass))


def scaled_density(scene, prepared, obj: int) -> float:
    """Return the density (kg/m^3) the physics uses for ``obj``.

    The material's density times the coarse model's ``density_scale`` (a lattice covers more
    than the dense volume; the mass stays that of the dense volume).
    """
    return float(scene.objects[obj].material.density) * float(
        getattr(prepared[obj].coarse, 'density_scale', 1.0))


def pair_contacts(scene, prepared, plan) -> List[PairContact]:
    """Return one :class:`PairContact` per collision pair of ``plan`` (same order).

    Pairs with an object prepared without its sphere tree (a physics node loads none) are
    left out: their parameters need the trees.
    """
    n = len(scene.objects)
    dynamics = [p.dynamics for p in plan.objects]
    materials = [spec.material for spec in scene.objects]
    trees: List[Optional[object]] = [prepared[i].tree for i in range(n)]
    pairs = [pair for pair in plan.pairs if all(trees[o] is not None for o in pair)]
    masses = [math.inf] * n
    for i in {o for pair in pairs for o in pair}:
        coarse = prepared[i].coarse
        masses[i] = side_mass(dynamics[i], trees[i], np.asarray(coarse.vertices),
                              np.asarray(coarse.tets), scaled_density(scene, prepared, i))
    return [pair_contact(pair, dynamics, materials, trees, masses, scene.time_step,
                         scene.contact.stiffness, scene.contact.damping)
            for pair in pairs]


def contact_limits(scene, prepared, plan, tree_objects: Sequence[int]):
    """Return (inverse_mass (S,) 1/kg, limits (5,)) for response.penalty_response.

    tree_objects: scene indices of the TreeSet's objects, in its order (spheres numbered as
    their trees concatenated). inverse_mass: 1 / mass of each sphere's V_i (0 for kinematic
    and static bodies). limits: (dt; 1 / MASS_SHARE; DISSIPATION dt; 2 ZETA; 1 when the
    damping is auto, else 0): every contact with a movable side takes the held force of the
    module docstring.
    """
    dt = scene.time_step
    parts = []
    for obj in tree_objects:
        dynamics = plan.objects[obj].dynamics
        tree = prepared[obj].tree
        count = int(np.asarray(tree.assoc_start).shape[0] - 1)
        if dynamics in ('kinematic', 'static'):
            parts.append(np.zeros(count))
            continue
        coarse = prepared[obj].coarse
        masses = lumped_vertex_masses(np.asarray(coarse.vertices), np.asarray(coarse.tets),
                                      scaled_density(scene, prepared, obj))
        if dynamics == 'rigid':
            parts.append(np.full(count, 1.0 / (RIGID_SHARE * float(masses.sum()))))
        else:
            parts.append(1.0 / sphere_set_masses(tree, masses))
    inverse_mass = np.concatenate(parts) if parts else np.zeros(0)
    limits = np.array([dt, 1.0 / MASS_SHARE, DISSIPATION * dt, 2.0 * ZETA,
                       1.0 if scene.contact.damping == 'auto' else 0.0])
    return inverse_mass, limits


def contact_warnings(contacts: Sequence[PairContact], names: Sequence[str],
                     dt: float) -> List[str]:
    """Say where the lightest contacts hold much less than the stiffness asked of them."""
    lines = []
    for c in contacts:
        label = f'{names[c.pair[0]]}-{names[c.pair[1]]}'
        if c.held_stiffness < 0.5 * c.stiffness:
            lines.append(
                f'{label}: contacts on the lightest sphere sets hold a static stiffness of '
                f'{c.held_stiffness:.3g} N/m of the {c.stiffness:.3g} N/m asked '
                f'({c.stiffness_source}): a force held over a time_step of {dt:g} s on a '
                f'contact mass of {c.mass:.3g} kg carries at most {c.mass / dt ** 2:.3g} N/m '
                '(m / dt^2), so contacts there sink deeper than the stiffness says; a shorter '
                'time_step holds more of it')
    return lines
