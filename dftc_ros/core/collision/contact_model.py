"""Penalty stiffness and damping per object pair that stay stable for the masses they act on.

The collision half answers once per cycle and the physics half holds those forces constant
over the whole cycle ``dt`` (explicit coupling), whatever substeps the FEM takes inside it.
For one contact spring k with damping c acting on a mass m, a held force gives the per-cycle map

    v' = v - (k x + c v) dt / m,    x' = x + v dt - (k x + c v) dt^2 / (2 m)

whose determinant is ``1 + k dt^2 / (2 m) - c dt / m``: the contact *gains* energy every cycle
unless ``c > k dt / 2``, and it is unstable once ``c dt / m >= 2``. So both the stiffness and the
damping have a mass-aware ceiling, and the damping a stiffness-aware floor:

    k <= ALPHA m / dt^2,    max(DISSIPATION k dt, 2 ZETA sqrt(k m)) <= c <= BETA m / dt.

``m`` is the mass a contact's force acts on: the bounds are applied per contact in the
response kernel (:func:`contact_limits`), from the masses of the two spheres' V_i. The
simulation loop spreads each sphere's force over its coarse vertices V_i by vertex mass
(response.mass_weights), so every vertex of V_i gets the same acceleration, as if V_i were one
mass ``sum(m_v)``. (The paper's even split would fling V_i's lightest vertex as if the set
weighed ``|V_i| * min(m_v)``: 30-40x less on a bunny coarse model with sliver tets.) A
sphere's side weighs its V_i (deformable body), a quarter of the body's mass (rigid: a contact
at the rim also turns it) or infinity (kinematic and static); the two sides combine like a
reduced mass. Heavy V_i pairs get the material stiffness, light ones only what they can carry
over one cycle.

``stiffness: auto`` (the default) derives the stiffness from the materials and the sphere sizes:
a Hertz / flat-punch estimate ``k_body = PUNCH E* r*`` with ``1/E* = sum (1 - nu^2) / E`` over
the deformable sides (kinematic, static and rigid bodies count as rigid) and ``r*`` the
effective radius of the two trees' median leaf spheres is how stiff the *bodies* are against
one sphere pair. When a side is an FEM body its mesh already supplies that compliance, so the
penalty spring only has to keep the spheres from sinking into each other: it acts in series
with the body, and a spring of ``k_body`` left a third of the force (tool_press: 2.5 N held
against the 8.0 N of Hertz for its 1 cm capsule 1.9 cm deep in the E 2e4 Pa block). Such a
pair takes ``SERIES_FACTOR k_body``; a pair of two rigid kinds takes ``k_body`` itself
(nothing else is compliant). Each contact then takes the mass-aware ceiling of its own V_i
pair. SERIES_FACTOR is measured, not derived: the coarse linear tets are themselves stiffer
than the continuum (validation report), so a near-rigid penalty over-shoots Hertz (factor 10:
16 N held on tool_press, 2.0x), 4 holds 8.9 N (1.1x, peak 9.0 N, no blow-ups; the scene's
former explicit 800 N/m: 9.3 N, peak 20 N) and is tested against Hertz in test_world.
Both scale with the object's size the same way as its own FEM (E r against rho r^3 / dt^2), so
the default carries over from 1 cm to 1 m objects. ``damping: auto`` is the lower bound above,
clipped to the ceiling, per contact. A number for either is used as given (an explicit
override); the warnings below say when it breaks a bound.
"""

import math
from typing import List, NamedTuple, Optional, Sequence, Tuple

import numpy as np

#: Flat-punch factor: a patch of radius a pressed d into an elastic half-space takes 2 a E* d.
PUNCH = 2.0
#: How much stiffer than the body's own punch stiffness the penalty spring of a pair with an
#: FEM side is (in series with the body; measured on tool_press, see the module docstring).
SERIES_FACTOR = 4.0
#: Stiffness ceiling as a fraction of m / dt^2. One held spring is stable up to 4 with enough
#: damping, but overlapping V_i add up on shared vertices: on TetGen coarse models 1 cm blobs
#: gained 23 % energy at 0.25 and lost energy at 0.1 (with the damping floor below). On
#: lattice models (the default) every leaf V_i is the 8 corners of one cell and a vertex sits
#: in up to 17 leaf V_i (10 on TetGen); with ~27 contacts at once the 1 cm blobs left at a
#: restitution of 1.048 (+18 % energy) at 0.1, 0.967 (+1.9 %) at 0.05, 0.90 (-10 %) at 0.03.
ALPHA = 0.03
#: Damping ceiling as a fraction of m / dt (explicit damping overshoots at c dt / m = 2).
BETA = 1.0
#: Damping floor as a multiple of k dt (1/2 is energy-neutral for one held spring; two blobs
#: still gained 6 % at 1 k dt, 1 cm blobs at the stiffness ceiling 7 % at 2 k dt and none at 4).
DISSIPATION = 4.0
#: Damping ratio asked of the contact oscillator of one V_i pair (when the bounds allow): at 0.1
#: two 1 m blobs gained 5 % energy (the heuristic sphere update is not conservative); 0.3 gives
#: a restitution of ~0.85 at 1 cm, 10 cm and 1 m on TetGen models; on lattice models 0.90, 0.69
#: and 0.52 (test_world's scaled blobs).
ZETA = 0.3
#: Share of a rigid body's mass a contact at its rim moves (rotation included).
RIGID_SHARE = 0.25


class PairContact(NamedTuple):
    """Penalty parameters of one scene pair (a, b) and how they were chosen.

    stiffness N/m, damping N s/m: the values on the pair's lightest V_i pair (auto) or the
    scene's; stiffness_source / damping_source: 'auto' or 'scene'. material_stiffness: the
    Hertz-like estimate, N/m (what heavy V_i pairs get); stable_stiffness, min_damping,
    max_damping: the bounds of the module docstring for the lightest V_i pair and dt.
    mass: the reduced mass of the lightest V_i pair, kg (inf between two immovable sides).
    """

    pair: Tuple[int, int]
    stiffness: float
    damping: float
    stiffness_source: str
    damping_source: str
    material_stiffness: float
    stable_stiffness: float
    min_damping: float
    max_damping: float
    mass: float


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
    mass = math.inf if inverse == 0.0 else 1.0 / inverse
    stable_k = ALPHA * mass / (dt * dt)
    k = min(material_k, stable_k) if stiffness == 'auto' else float(stiffness)
    low = max(DISSIPATION * k * dt, 2.0 * ZETA * math.sqrt(k * mass) if math.isfinite(mass)
              else DISSIPATION * k * dt)
    high = BETA * mass / dt
    c = min(low, high) if damping == 'auto' else float(damping)
    return PairContact((int(a), int(b)), float(k), float(c),
                       'auto' if stiffness == 'auto' else 'scene',
                       'auto' if damping == 'auto' else 'scene',
                       float(material_k), float(stable_k), float(low),
                       float(high), float(mass))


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
    and static bodies). limits: (ALPHA / dt^2 when the stiffness is auto, else inf; BETA / dt;
    DISSIPATION dt; 2 ZETA; 1 when the damping is auto, else 0).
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
    limits = np.array([ALPHA / (dt * dt) if scene.contact.stiffness == 'auto' else math.inf,
                       BETA / dt, DISSIPATION * dt, 2.0 * ZETA,
                       1.0 if scene.contact.damping == 'auto' else 0.0])
    return inverse_mass, limits


def contact_warnings(contacts: Sequence[PairContact], names: Sequence[str],
                     dt: float) -> List[str]:
    """Say which explicit (scene) settings break the stability or dissipation bounds."""
    lines = []
    for c in contacts:
        label = f'{names[c.pair[0]]}-{names[c.pair[1]]}'
        if c.stiffness_source == 'scene' and c.stiffness > c.stable_stiffness * (1.0 + 1e-9):
            lines.append(
                f'{label}: contact stiffness {c.stiffness:g} N/m exceeds the '
                f'{c.stable_stiffness:.3g} N/m that a contact mass of {c.mass:.3g} kg carries '
                f'over a time_step of {dt:g} s ({ALPHA:g} m / dt^2); contacts may ring or blow '
                'up: use contact.stiffness auto (the material estimate '
                f'{c.material_stiffness:.3g} N/m, held per contact by its masses)')
        floor = 2.0 * c.stiffness * dt
        if c.damping < floor * (1.0 - 1e-9):
            lines.append(
                f'{label}: contact.damping {c.damping:g} N s/m is below 2 x stiffness x '
                f'time_step = {floor:.3g} N s/m: contacts may gain energy (auto: '
                f'{min(c.min_damping, c.max_damping):.3g} N s/m)')
        if c.damping_source == 'scene' and c.damping > c.max_damping * (1.0 + 1e-9):
            lines.append(
                f'{label}: contact.damping {c.damping:g} N s/m exceeds {c.max_damping:.3g} N s/m '
                f'(contact mass {c.mass:.3g} kg / time_step): the damping overshoots and '
                'contacts may blow up; use contact.damping auto')
        if c.stiffness_source == 'auto' and c.stiffness < 0.5 * c.material_stiffness:
            lines.append(
                f'{label}: contacts on the lightest sphere sets are held at '
                f'{c.stiffness:.3g} N/m, below the material estimate '
                f'{c.material_stiffness:.3g} N/m, so that a contact mass of {c.mass:.3g} kg '
                f'stays stable over a time_step of {dt:g} s: fast objects may sink into each '
                'other there; a time_step of '
                f'{dt * math.sqrt(c.stiffness / c.material_stiffness):.2g} s would let the '
                'material stiffness act')
    return lines
