"""``dftc report validation``: the coarse FEM against textbook mechanics.

Each check compares what the model does with an analytic (or the model's own exact) answer:

* cantilever (3 resolutions): tip deflection of a clamped 200 x 20 x 20 mm beam under its own
  weight (static Newton solve) against Euler-Bernoulli ``q L^4 / (8 E I)``. The ratio below 1
  is how much too stiff the coarse linear tets are in bending (reported in the markdown);
* axial bar: tip displacement of the same bar pulled by a body force along it,
  ``rho g L^2 / (2 E)``;
* first bending frequency of the clamped beam (generalized eigenproblem on the exact tangent
  at rest, lumped masses) against ``1.8751^2 sqrt(E I / (rho A L^4))``, and the ratio of the
  two first bending modes (a square beam has a degenerate pair);
* energy drift: undamped cube released from 50 % compression, total energy after 0.3 s
  (symplectic Euler and RK4) against the start;
* implicit cantilever: a damped clamped beam stepped by the implicit integrator at 1 ms
  until it rests, tip deflection against the model's own static solution;
* rotation invariance: elastic energy and force magnitudes of a deformed mesh rotated;
* Hertz contact: a ball pressed on the ground by its weight (static), centre approach against
  Hertz ``(9 F^2 / (16 R E*^2))^(1/3)``, E* = E / (1 - nu^2) (rigid plane);
* resting contact: a soft cube settled on the ground under RK4: ground force against its
  weight, sag against the model's static solution, kinetic energy left;
* steel ball at 20 m/s onto the ground: lowest centre height against its radius.

The cantilever and bar meshes are mirror-symmetric (24 tets a cell, _validation_meshes.py).
Writes ``DIR/validation.csv`` (columns ``check, mesh, expected, measured, ratio``) and
``DIR/validation.md``.
"""

import csv
import math
from pathlib import Path
import time

from dftc_ros.core.coarse.tet_grid import box_tet_mesh
from dftc_ros.core.physics.deformable import DeformableBody
from dftc_ros.core.physics.fem import (elastic_energy, elastic_parameters, lumped_masses,
                                       prepare_tets, tet_forces)
from dftc_ros.core.physics.ground import GroundPlane
from dftc_ros.core.physics.material import Material
from dftc_ros.core.physics.static import (body_static_equilibrium, static_equilibrium,
                                          StaticProblem)
from dftc_ros.core.physics.tangent import TangentAssembler
from dftc_ros.reports._validation_meshes import sphere_mesh, symmetric_box_mesh
import numpy as np
import scipy.sparse.linalg

DESCRIPTION = ('Coarse FEM against textbook mechanics (cantilever, bar, frequency, energy, '
               'rotation, Hertz, resting contact): CSV and markdown.')

COLUMNS = ('check', 'mesh', 'expected', 'measured', 'ratio')
LENGTH, WIDTH = 0.2, 0.02
BEAM = Material(1e5, 0.3, 1000.0)
RESOLUTIONS = ((10, 1, 1), (20, 2, 2), (40, 4, 4))
QUICK_RESOLUTIONS = ((5, 1, 1), (10, 1, 1), (20, 2, 2))


def add_arguments(parser) -> None:
    parser.add_argument('--out', required=True, help='output folder')
    parser.add_argument('--quick', action='store_true',
                        help='coarser beams and shorter runs (a smoke test, minutes less)')


def _row(check, mesh, expected, measured):
    ratio = measured / expected if expected != 0.0 else math.nan
    return {'check': check, 'mesh': mesh, 'expected': float(expected),
            'measured': float(measured), 'ratio': float(ratio)}


def _beam(cells):
    vertices, tets = symmetric_box_mesh((LENGTH, WIDTH, WIDTH), cells)
    geometry = prepare_tets(vertices, tets, 'beam')
    masses = lumped_masses(geometry, BEAM.density, len(vertices))
    clamped = np.flatnonzero(vertices[:, 0] < 1e-9)
    tip = np.flatnonzero(vertices[:, 0] > LENGTH - 1e-9)
    label = f'{cells[0]}x{cells[1]}x{cells[2]} cells, {len(tets)} tets'
    return vertices, geometry, masses, clamped, tip, label


def _static_displacement(cells, gravity):
    vertices, geometry, masses, clamped, tip, label = _beam(cells)
    params = elastic_parameters(BEAM)
    problem = StaticProblem(geometry, params, masses[:, None] * np.asarray(gravity), clamped)
    solved = static_equilibrium(problem, vertices, source=f'beam {label}')
    return (solved - vertices)[tip].mean(axis=0), label


def cantilever_rows(resolutions):
    """Tip deflection under self-weight against Euler-Bernoulli, per resolution."""
    g = 0.05  # m/s^2: a 1.5 % of L deflection, well inside the linear range
    inertia = WIDTH ** 4 / 12.0
    q = BEAM.density * g * WIDTH * WIDTH
    expected = q * LENGTH ** 4 / (8.0 * BEAM.youngs_modulus * inertia)
    rows = []
    for cells in resolutions:
        displacement, label = _static_displacement(cells, (0.0, 0.0, -g))
        rows.append(_row('cantilever tip deflection (m)', label, expected, -displacement[2]))
    return rows


def axial_rows(cells):
    g = 1.0
    expected = BEAM.density * g * LENGTH ** 2 / (2.0 * BEAM.youngs_modulus)
    displacement, label = _static_displacement(cells, (g, 0.0, 0.0))
    return [_row('axial bar tip displacement (m)', label, expected, displacement[0])]


def frequency_rows(cells):
    vertices, geometry, masses, clamped, _, label = _beam(cells)
    params = elastic_parameters(BEAM)
    assembler = TangentAssembler(geometry, len(vertices))
    stiffness, _, _ = assembler.assemble(vertices, np.zeros_like(vertices), params, False)
    free = np.ones(len(vertices), dtype=bool)
    free[clamped] = False
    dofs = np.flatnonzero(np.repeat(free, 3))
    k = assembler.matrix(-stiffness)[dofs][:, dofs].tocsc()
    m = scipy.sparse.diags(np.repeat(masses, 3)[dofs]).tocsc()
    values = scipy.sparse.linalg.eigsh(k, k=2, M=m, sigma=0.0, which='LM',
                                       return_eigenvectors=False)
    omega = np.sort(np.sqrt(np.abs(values)))
    inertia = WIDTH ** 4 / 12.0
    expected = 1.8751 ** 2 * math.sqrt(BEAM.youngs_modulus * inertia / (
        BEAM.density * WIDTH * WIDTH * LENGTH ** 4))
    return [_row('first bending frequency (rad/s)', label, expected, omega[0]),
            _row('bending pair, second / first mode', label, 1.0, omega[1] / omega[0])]


def implicit_rows():
    """Tip deflection of a damped beam at rest after implicit 1 ms steps vs its static solution."""
    rest, tets = symmetric_box_mesh((LENGTH, WIDTH, WIDTH), (10, 1, 1))
    beam = Material(1e7, 0.3, 1000.0, damping_phi=0.0, damping_psi=2e5)  # ~0.5 of critical
    clamped = np.flatnonzero(rest[:, 0] < 1e-9)
    tip = np.flatnonzero(rest[:, 0] > LENGTH - 1e-9)
    body = DeformableBody(rest, tets, beam, 'implicit', fixed=clamped)
    for _ in range(600):
        body.step(1e-3)
    static = body_static_equilibrium(body, start=rest)
    return [_row('implicit 1 ms steps: cantilever tip deflection at rest (m)',
                 f'10x1x1 cells, {len(tets)} tets, E 10 MPa', -(static - rest)[tip, 2].mean(),
                 -(body.positions - rest)[tip, 2].mean())]


def energy_rows(duration):
    rows = []
    rest, tets = box_tet_mesh((0.1, 0.1, 0.1), (3, 3, 3))
    squeezed = rest.copy()
    squeezed[:, 2] *= 0.5
    for integrator in ('symplectic', 'rk4'):
        body = DeformableBody(rest, tets, Material(5e4, 0.3, 1000.0), integrator,
                              gravity=(0, 0, 0), positions=squeezed)
        start = body.energy().total
        for _ in range(int(round(duration / 1e-3))):
            body.step(1e-3)
        rows.append(_row(f'energy after {duration:g} s from 50 % compression, {integrator} (J)',
                         f'3x3x3 cube, {len(tets)} tets', start, body.energy().total))
    return rows


def rotation_rows():
    rest, tets = symmetric_box_mesh((0.1, 0.06, 0.04), (3, 2, 2))
    rng = np.random.default_rng(0)
    deformed = rest + 0.004 * rng.standard_normal(rest.shape)
    axis = rng.standard_normal(3)
    axis /= np.linalg.norm(axis)
    angle = 1.1
    cross = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rotation = np.eye(3) + math.sin(angle) * cross + (1 - math.cos(angle)) * cross @ cross
    geometry = prepare_tets(rest, tets)
    params = elastic_parameters(BEAM)
    label = f'3x2x2 cells, {len(tets)} tets, rotated 1.1 rad'
    zero = np.zeros_like(rest)
    energy = elastic_energy(deformed, geometry, params)
    turned = elastic_energy(deformed @ rotation.T, geometry, params)
    forces = tet_forces(deformed, zero, geometry, params)
    turned_forces = tet_forces(deformed @ rotation.T, zero, geometry, params)
    error = np.abs(turned_forces - forces @ rotation.T).max() / np.abs(forces).max()
    return [_row('rotation invariance, elastic energy (J)', label, energy, turned),
            _row('rotation invariance, force error / max force', label, 1.0, 1.0 + error)]


def hertz_rows():
    radius = 0.05
    material = Material(1e5, 0.3, 1000.0)
    vertices, tets = sphere_mesh(radius, 2)
    vertices = vertices - np.array([0.0, 0.0, vertices[:, 2].min()])  # resting on z = 0
    g = 10.0
    body = DeformableBody(vertices, tets, material, gravity=(0.0, 0.0, -g),
                          ground=GroundPlane(0.0, 2e4, 20.0), name='hertz ball')
    solved = body_static_equilibrium(body, start=vertices)
    masses = body.masses
    approach = float(np.dot(masses, vertices[:, 2] - solved[:, 2]) / masses.sum())
    force = body.total_mass * g
    e_star = material.youngs_modulus / (1.0 - material.poisson_ratio ** 2)
    expected = (9.0 * force ** 2 / (16.0 * radius * e_star ** 2)) ** (1.0 / 3.0)
    return [_row('Hertz: ball centre approach under its weight (m)',
                 f'icosphere ball R 50 mm, {len(tets)} tets', expected, approach)]


def steel_rows(duration):
    radius = 0.05
    vertices, tets = sphere_mesh(radius, 1)
    lift = np.array([0.0, 0.0, 0.002 * radius - vertices[:, 2].min()])  # 0.1 mm gap
    steel = Material(2e11, 0.3, 7800.0, damping_psi=1e5)
    body = DeformableBody(vertices, tets, steel, gravity=(0.0, 0.0, -9.81),
                          ground=GroundPlane(0.0, 2e4, 20.0),
                          positions=vertices + lift,
                          velocities=np.tile([0.0, 0.0, -20.0], (len(vertices), 1)),
                          name='steel ball')
    lowest = math.inf
    for _ in range(int(round(duration / 1e-4))):
        body.step(1e-4)
        centre = float(np.dot(body.masses, body.positions[:, 2]) / body.total_mass)
        lowest = min(lowest, centre)
    return [_row('steel ball at 20 m/s: lowest centre height (m)',
                 f'icosphere ball R 50 mm, {len(tets)} tets', radius, lowest)]


def resting_rows(duration):
    rest, tets = box_tet_mesh((0.1, 0.1, 0.1), (3, 3, 3))
    material = Material(2e4, 0.3, 1000.0, damping_psi=50.0)
    body = DeformableBody(rest, tets, material, 'rk4', ground=GroundPlane(0.0, 2e4, 20.0))
    for _ in range(int(round(duration / 1e-3))):
        report = body.step(1e-3)
    label = f'3x3x3 cube on the ground, rk4, {len(tets)} tets'
    static = body_static_equilibrium(body, start=rest)
    top = rest[:, 2] > 0.1 - 1e-9
    weight = body.total_mass * 9.81
    return [_row('resting contact: ground force (N)', label, weight, report.ground_force),
            _row('resting contact: sag (m)', label, 0.1 - static[top, 2].mean(),
                 0.1 - body.positions[top, 2].mean()),
            _row('resting contact: kinetic energy / (m g h)', label, 1.0,
                 1.0 + report.energy.kinetic / (weight * 0.1))]


def write_markdown(path: Path, rows, seconds: float) -> None:
    lines = ['# Coarse FEM validation', '',
             'Generated by `dftc report validation`; see dftc_ros/reports/validation.py for '
             'the setups. ratio = measured / expected.', '',
             '| check | mesh | expected | measured | ratio |', '|---|---|---:|---:|---:|']
    for r in rows:
        lines.append(f"| {r['check']} | {r['mesh']} | {r['expected']:.5g} | "
                     f"{r['measured']:.5g} | {r['ratio']:.4f} |")
    bending = [r for r in rows if r['check'].startswith('cantilever')]
    lines += ['', '## How stiff the coarse model is', '']
    for r in bending:
        lines.append(f"- {r['mesh']}: the tip deflects {r['ratio']:.3f} of Euler-Bernoulli, "
                     f"i.e. the linear tets are {1.0 / r['ratio']:.2f}x too stiff in bending.")
    lines += ['', 'Linear (constant-strain) tetrahedra are too stiff in bending at coarse '
              'resolution (shear locking) and lock volumetrically as nu approaches 0.5 '
              '(a scene with nu >= 0.45 is warned about at load). The ratio converges to 1 '
              'with refinement (the rows above); a coarse model of a few hundred tets is '
              'therefore a stiffer body than its material.', '',
              f'Run time {seconds:.0f} s.']
    path.write_text('\n'.join(lines) + '\n')


def run(args) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    quick = bool(args.quick)
    resolutions = QUICK_RESOLUTIONS if quick else RESOLUTIONS
    rows = cantilever_rows(resolutions)
    rows += axial_rows(resolutions[1])
    rows += frequency_rows(resolutions[1])
    rows += energy_rows(0.1 if quick else 0.3)
    rows += implicit_rows()
    rows += rotation_rows()
    rows += hertz_rows()
    rows += resting_rows(0.6 if quick else 1.2)
    rows += steel_rows(0.002 if quick else 0.02)
    with open(out / 'validation.csv', 'w', newline='') as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    write_markdown(out / 'validation.md', rows, time.perf_counter() - started)
    for r in rows:
        print(f"{r['check']:<62} {r['mesh']:<40} {r['expected']:>11.4g} "
              f"{r['measured']:>11.4g} {r['ratio']:>8.4f}")
    print(f'wrote {out / "validation.csv"} and {out / "validation.md"}')
    return 0
