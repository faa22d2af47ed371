"""``dftc bench fem``: speed of the coarse FEM, the integrators and dense steering, with peers.

Uses the coarse tet models that the mesh pipeline builds for the Stanford bunny and dragon
(``NAME-5000.obj``, default coarse size; the dragon scaled to 0.2 m like the scenes) with the
scenes' default material (E 5e4 Pa, nu 0.3, rho 1000 kg/m^3, psi 2 Pa s) and ground (k 2e4
N/m, c 20 N s/m). Measured in one run, medians of repeated timings:

1. tet force evaluations per second of the numba kernel (damped and undamped), against a
   vectorized numpy implementation of the same formula (ratio), and on a large box mesh
   that does not fit the caches; ns per tet of the damped kernel and of the fully monitored
   pass (forces, energy, health, stable-step bounds) that ends every step;
2. simulated seconds per wall second of a DeformableBody dropped on the ground, per
   integrator, at the scenes' 1 ms cycle (substeps as the body plans them);
3. dense steering (rigid links and barycentric) of 5k, 50k and 500k dense vertices (the
   dense mesh subdivided), ms per call and per 100k vertices;
4. peers on the same tets, material and ground, side by side: PyBullet's deformable FEM
   (Neo-Hookean, our tets written as a .vtk file, dt 1/240 s) and MuJoCo's flexcomp
   (``type="direct"`` with our tets, Euler, at the largest of 2, 1, 0.5, 0.25, 0.1 ms that
   it runs stably for the whole run), as
   simulated seconds per wall second and our ratio to them; ours (rk4 and implicit) and the
   peers are timed in turn, PEER_ROUNDS rounds; the ratios are the medians of each round's
   own ratio (ours against the peer timed just after it), so a change of the machine's load
   between rounds cancels out and one slow round moves the figure by at most one rank.
"""

import math
import os
from pathlib import Path
import tempfile
import time

from dftc_ros.bench.timing import median_time
from dftc_ros.core.coarse.coarse import build_coarse_model, CoarseParams
from dftc_ros.core.coarse.steering import (bind_barycentric, bind_rigid_links, steer_barycentric,
                                           steer_dense)
from dftc_ros.core.coarse.tet_grid import box_tet_mesh
from dftc_ros.core.errors import DftcError
from dftc_ros.core.mesh.mesh_io import load_mesh, shared_mesh_folder
from dftc_ros.core.physics.deformable import DeformableBody
from dftc_ros.core.physics.fem import (accumulate_tet_forces,
                                       accumulate_tet_forces_monitored, elastic_parameters,
                                       MONITOR_FIELDS, prepare_tets)
from dftc_ros.core.physics.ground import GroundPlane
from dftc_ros.core.physics.material import Material
import numpy as np

DESCRIPTION = ('Coarse FEM: tet force evaluations/s, simulated s per wall s per integrator, '
               'dense steering, against PyBullet and MuJoCo.')

MODELS = {'bunny': 1.0, 'dragon': 0.2}
MATERIAL = Material(5.0e4, 0.3, 1000.0, damping_phi=0.0, damping_psi=2.0)
GROUND = GroundPlane(0.0, 2.0e4, 20.0)
CYCLE = 1e-3
STEERING_SIZES = (5000, 50000, 500000)


def add_arguments(parser) -> None:
    parser.add_argument('--meshes', default=None,
                        help='folder with bunny-5000.obj and dragon-5000.obj (default: '
                             '$DFTC_MESH_DIR, else ../shared/meshes beside the repository)')
    parser.add_argument('--repeats', type=int, default=30, help='timed runs per kernel figure')
    parser.add_argument('--seconds', type=float, default=0.3,
                        help='simulated seconds per integrator and peer run (default 0.3)')
    parser.add_argument('--no-peers', action='store_true', help='skip PyBullet and MuJoCo')


def numpy_tet_forces(positions, velocities, geometry, params):
    """Vectorized numpy version of the element formula (the baseline of the kernel)."""
    tets = geometry.tets
    b = geometry.inv_rest_edges
    ds = np.stack([positions[tets[:, k]] - positions[tets[:, 0]] for k in (1, 2, 3)], axis=2)
    dv = np.stack([velocities[tets[:, k]] - velocities[tets[:, 0]] for k in (1, 2, 3)], axis=2)
    f = ds @ b
    fdot = dv @ b
    eye = np.eye(3)
    strain = 0.5 * (np.einsum('tki,tkj->tij', f, f) - eye)
    rate = np.einsum('tki,tkj->tij', f, fdot)
    rate = 0.5 * (rate + rate.transpose(0, 2, 1))
    stress = 2 * params.lame_mu * strain + 2 * params.damping_psi * rate \
        + (params.lame_lambda * np.trace(strain, axis1=1, axis2=2)
           + params.damping_phi * np.trace(rate, axis1=1, axis2=2))[:, None, None] * eye
    piola = f @ stress
    det = np.linalg.det(f)
    active = det < params.inversion_threshold
    if np.any(active):
        cof = det[active, None, None] * np.linalg.inv(f[active]).transpose(0, 2, 1)
        piola[active] -= (params.inversion_stiffness
                          * (params.inversion_threshold - det[active]))[:, None, None] * cof
    h = -geometry.rest_volumes[:, None, None] * piola @ b.transpose(0, 2, 1)
    forces = np.zeros_like(positions)
    for k in range(3):
        np.add.at(forces, tets[:, k + 1], h[:, :, k])
        np.add.at(forces, tets[:, 0], -h[:, :, k])
    return forces


class Model:
    """A coarse model: dense surface, coarse vertices and tets, surface vertex ids."""

    def __init__(self, name, dense, coarse):
        self.name = name
        self.dense = dense
        self.vertices = np.ascontiguousarray(coarse.vertices, dtype=np.float64)
        self.tets = np.ascontiguousarray(coarse.tets, dtype=np.int32)
        self.surface = np.asarray(coarse.surface_vertices)
        self.lift = 0.002 - float(self.vertices[:, 2].min())


def load_models(folder: Path):
    models = []
    for name, scale in MODELS.items():
        dense = load_mesh(folder / f'{name}-5000.obj', scale)
        models.append(Model(name, dense, build_coarse_model(dense, CoarseParams())))
    return models


def force_throughput(models, repeats):
    print('\n1. tet force evaluations (numba kernel vs vectorized numpy; one core; ns/tet: the '
          'damped kernel and the monitored pass that ends every step)')
    print(f'{"mesh":>14} {"tets":>7} {"damped Mtet/s":>14} {"undamped Mtet/s":>16} '
          f'{"numpy Mtet/s":>13} {"ratio":>7} {"ns/tet":>7} {"monitored ns/tet":>17}')
    params = elastic_parameters(MATERIAL)
    undamped = params._replace(damping_phi=0.0, damping_psi=0.0)
    big, big_tets = box_tet_mesh((0.3, 0.3, 0.3), (20, 20, 20))
    meshes = [(m.name, m.vertices, m.tets) for m in models] + [('box 20^3', big, big_tets)]
    rng = np.random.default_rng(0)
    for name, rest, tets in meshes:
        geometry = prepare_tets(rest, tets, name)
        x = rest + 1e-3 * np.ptp(rest) * rng.standard_normal(rest.shape)
        v = 0.1 * rng.standard_normal(rest.shape)
        forces = np.zeros_like(rest)
        stats = np.zeros(len(MONITOR_FIELDS))
        inner = max(1, int(2e5 // len(tets)))
        figures = []
        for p in (params, undamped):
            def call(p=p):
                accumulate_tet_forces(x, v, geometry.tets, geometry.inv_rest_edges,
                                      geometry.rest_volumes, p.lame_lambda, p.lame_mu,
                                      p.damping_phi, p.damping_psi, p.inversion_stiffness,
                                      p.inversion_threshold, p.damped, forces)
            figures.append(len(tets) / median_time(call, repeats, inner) / 1e6)

        def monitored(p=params):
            accumulate_tet_forces_monitored(
                x, v, geometry.tets, geometry.inv_rest_edges, geometry.rest_volumes,
                geometry.gradient_norms, MATERIAL.density, p.lame_lambda, p.lame_mu,
                p.damping_phi, p.damping_psi, p.inversion_stiffness, p.inversion_threshold,
                p.damped, forces, stats, True)
        monitored_ns = median_time(monitored, repeats, inner) / len(tets) * 1e9
        numpy_rate = len(tets) / median_time(lambda: numpy_tet_forces(x, v, geometry, params),
                                             max(3, repeats // 5)) / 1e6
        print(f'{name:>14} {len(tets):>7} {figures[0]:>14.1f} {figures[1]:>16.1f} '
              f'{numpy_rate:>13.2f} {figures[0] / numpy_rate:>6.0f}x {1e3 / figures[0]:>7.1f} '
              f'{monitored_ns:>17.1f}')


def ours_realtime(model, integrator, seconds):
    """Return (ms per 1 ms step, mean substeps, sim s per wall s, ok, monitoring fraction).

    The monitoring fraction is DeformableBody's own measure (StepReport.monitoring_fraction)
    over the timed steps.
    """
    rest = model.vertices
    body = DeformableBody(rest, model.tets, MATERIAL, integrator=integrator, ground=GROUND,
                          positions=rest + np.array([0.0, 0.0, model.lift]), name=model.name)
    for _ in range(20):
        body.step(CYCLE)  # warm-up: compile, settle the first contact
    steps = max(10, int(seconds / CYCLE))
    substeps = []
    ok = True
    body.step_seconds = body.monitoring_seconds = 0.0
    began = time.perf_counter()
    for _ in range(steps):
        report = body.step(CYCLE)
        substeps.append(report.substeps)
        ok = ok and report.ok
    wall = (time.perf_counter() - began) / steps
    ok = ok and bool(np.all(np.isfinite(body.positions)))
    return (wall * 1e3, float(np.mean(substeps)), CYCLE / wall, ok,
            body.monitoring_fraction)


def integrator_speed(models, seconds):
    print('\n2. DeformableBody on the ground, 1 ms cycle (dropped 2 mm, then resting)')
    print(f'{"model":>8} {"tets":>6} {"integrator":>11} {"ms/step":>8} {"substeps":>9} '
          f'{"sim s/wall s":>13} {"Mtet evals/s":>13} {"monitoring":>11}')
    results = {}
    for model in models:
        for integrator in ('rk4', 'symplectic', 'implicit'):
            ms, substeps, ratio, ok, monitoring = ours_realtime(model, integrator, seconds)
            evals = {'rk4': 4, 'symplectic': 1, 'implicit': 1}[integrator]
            rate = len(model.tets) * substeps * evals / (ms * 1e-3) / 1e6
            results[(model.name, integrator)] = ratio
            print(f'{model.name:>8} {len(model.tets):>6} {integrator:>11} {ms:>8.2f} '
                  f'{substeps:>9.1f} {ratio:>13.2f} {rate:>13.1f} {monitoring:>10.1%}'
                  + ('' if ok else '  FAILED'))
    return results


def subdivided(dense, count):
    """Return the first ``count`` vertices of the dense mesh subdivided until it has enough."""
    import trimesh

    vertices, faces = dense.vertices, dense.faces
    while len(vertices) < count:
        vertices, faces = trimesh.remesh.subdivide(vertices, faces)
    return np.ascontiguousarray(vertices[:count])


def steering_speed(models, repeats):
    print('\n3. dense steering (Eq. 1, 9-10 rigid links; barycentric embedding)')
    print(f'{"model":>8} {"dense":>8} {"links ms":>9} {"per 100k":>9} {"bary ms":>8} '
          f'{"per 100k":>9}')
    for model in models:
        rng = np.random.default_rng(1)
        coarse = model.vertices + 1e-3 * rng.standard_normal(model.vertices.shape)
        for count in STEERING_SIZES:
            dense = subdivided(model.dense, count)
            links = bind_rigid_links(dense, model.vertices, model.surface, source=model.name)
            embedding = bind_barycentric(dense, model.vertices, model.tets, source=model.name)
            out = np.empty_like(dense)
            inner = max(1, int(2e5 // count))
            links_time = median_time(lambda: steer_dense(links, coarse, out), repeats, inner)
            bary_time = median_time(lambda: steer_barycentric(embedding, coarse, out), repeats,
                                    inner)
            print(f'{model.name:>8} {count:>8} {links_time * 1e3:>9.3f} '
                  f'{links_time * 1e3 * 1e5 / count:>9.3f} {bary_time * 1e3:>8.3f} '
                  f'{bary_time * 1e3 * 1e5 / count:>9.3f}')


def write_vtk(path: Path, vertices: np.ndarray, tets: np.ndarray) -> None:
    """Write a legacy ASCII VTK unstructured grid of tets (cell type 10)."""
    lines = ['# vtk DataFile Version 2.0', 'dftc coarse tets', 'ASCII',
             'DATASET UNSTRUCTURED_GRID', f'POINTS {len(vertices)} double']
    lines += [' '.join(f'{c:.9g}' for c in row) for row in vertices]
    lines.append(f'CELLS {len(tets)} {5 * len(tets)}')
    lines += ['4 ' + ' '.join(str(int(i)) for i in row) for row in tets]
    lines.append(f'CELL_TYPES {len(tets)}')
    lines += ['10'] * len(tets)
    path.write_text('\n'.join(lines) + '\n')


def pybullet_speed(model, seconds):
    """Return (ms per step, sim s per wall s, ok) of PyBullet's deformable on our tets."""
    import pybullet
    import pybullet_data

    mass = MATERIAL.density * float(prepare_tets(model.vertices, model.tets).rest_volumes.sum())
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f'{model.name}.vtk'
        write_vtk(path, model.vertices + np.array([0.0, 0.0, model.lift]), model.tets)
        client = pybullet.connect(pybullet.DIRECT)
        try:
            pybullet.resetSimulation(pybullet.RESET_USE_DEFORMABLE_WORLD,
                                     physicsClientId=client)
            pybullet.setGravity(0, 0, -9.81, physicsClientId=client)
            pybullet.setAdditionalSearchPath(pybullet_data.getDataPath())
            pybullet.loadURDF('plane.urdf', physicsClientId=client)
            body = pybullet.loadSoftBody(
                str(path), basePosition=[0, 0, 0], scale=1.0, mass=mass, useNeoHookean=1,
                NeoHookeanMu=MATERIAL.lame_mu, NeoHookeanLambda=MATERIAL.lame_lambda,
                NeoHookeanDamping=0.01, collisionMargin=0.001, useSelfCollision=0,
                frictionCoeff=0.5, useFaceContact=1, physicsClientId=client)
            dt = 1.0 / 240.0
            pybullet.setTimeStep(dt, physicsClientId=client)
            for _ in range(10):
                pybullet.stepSimulation(physicsClientId=client)
            steps = max(10, int(seconds / dt))
            began = time.perf_counter()
            for _ in range(steps):
                pybullet.stepSimulation(physicsClientId=client)
            wall = (time.perf_counter() - began) / steps
            _, vertices = pybullet.getMeshData(body, -1,
                                               flags=pybullet.MESH_DATA_SIMULATION_MESH,
                                               physicsClientId=client)
            vertices = np.asarray(vertices)
            ok = bool(np.all(np.isfinite(vertices)) and np.ptp(vertices[:, 2]) < 10.0)
        finally:
            pybullet.disconnect(client)
    return wall * 1e3, dt / wall, ok


MUJOCO_STEPS = (0.002, 0.001, 0.0005, 0.00025, 0.0001)


def mujoco_speed(model, seconds, steps_to_try=MUJOCO_STEPS):
    """Return (dt, ms per step, sim s per wall s, ok) of MuJoCo's flexcomp on our tets.

    Tries the time steps ``steps_to_try`` (s) in order and returns the first that runs the
    whole run stably (else the last).
    """
    import mujoco

    mass = MATERIAL.density * float(prepare_tets(model.vertices, model.tets).rest_volumes.sum())
    lifted = model.vertices + np.array([0.0, 0.0, model.lift])
    points = ' '.join(f'{c:.7g}' for c in lifted.ravel())
    elements = ' '.join(str(int(i)) for i in model.tets.ravel())
    last = None
    for dt in steps_to_try:
        xml = (f'<mujoco><option timestep="{dt}" integrator="Euler"/>'
               '<worldbody><geom type="plane" size="2 2 0.1"/>'
               f'<flexcomp name="body" type="direct" dim="3" point="{points}" '
               f'element="{elements}" mass="{mass:.6g}" radius="0.001">'
               f'<elasticity young="{MATERIAL.youngs_modulus}" '
               f'poisson="{MATERIAL.poisson_ratio}" damping="0.001"/>'
               '<contact condim="3" selfcollide="none"/><edge equality="false"/>'
               '</flexcomp></worldbody></mujoco>')
        mj_model = mujoco.MjModel.from_xml_string(xml)
        data = mujoco.MjData(mj_model)
        steps = max(10, int(seconds / dt))
        began = time.perf_counter()
        for _ in range(steps):
            mujoco.mj_step(mj_model, data)
        wall = (time.perf_counter() - began) / steps
        ok = bool(data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 0
                  and np.all(np.isfinite(data.qpos)))
        last = (dt, wall * 1e3, dt / wall, ok)
        if ok:
            return last
    return last


#: Rounds of the peer section: ours and each peer timed in turn, per-round ratios.
PEER_ROUNDS = 5


def paired_ratios(ours, theirs):
    """Return the median over rounds of ours[k] / theirs[k] (sim s per wall s each)."""
    return float(np.median([a / b for a, b in zip(ours, theirs)]))


def peers(models, seconds, rounds=PEER_ROUNDS):
    """Time ours (rk4, implicit) and the peers in turn, ``rounds`` times; print medians.

    Interleaved so that a change of the machine's load hits every simulator alike: each
    round runs our body with both integrators, PyBullet and MuJoCo (at the time step chosen
    in the first round) for ``seconds`` simulated seconds each.
    """
    print(f'\n4. peers on the same tets, material and ground (simulated s per wall s; medians '
          f'of {rounds} interleaved rounds; ratios: medians of the per-round ratios)')
    print(f'{"model":>8} {"tets":>6} {"simulator":>28} {"ms/step":>8} {"sim s/wall s":>13} '
          f'{"ours rk4 / it":>14} {"ours impl / it":>15}')
    have_pybullet = have_mujoco = True
    for model in models:
        samples = {}   # simulator name -> list of (ms, ratio, ok)
        mujoco_step = None
        for _ in range(rounds):
            for integrator in ('rk4', 'implicit'):
                ms, _, ratio, ok, _ = ours_realtime(model, integrator, seconds)
                samples.setdefault(f'ours {integrator}', []).append((ms, ratio, ok))
            if have_pybullet:
                try:
                    samples.setdefault('PyBullet deformable 1/240 s', []).append(
                        pybullet_speed(model, seconds))
                except ImportError:
                    have_pybullet = False
                    print('   (pybullet not installed: scripts/setup.sh --bench, or '
                          'pip install -e ".[bench]")')
            if have_mujoco:
                try:
                    dt, ms, ratio, ok = mujoco_speed(
                        model, seconds, MUJOCO_STEPS if mujoco_step is None else (mujoco_step,))
                    mujoco_step = dt
                    samples.setdefault(f'MuJoCo flexcomp Euler {dt * 1e3:g} ms', []).append(
                        (ms, ratio, ok))
                except ImportError:
                    have_mujoco = False
                    print('   (mujoco not installed: scripts/setup.sh --bench, or '
                          'pip install -e ".[bench]")')
        medians = {name: (float(np.median([r[0] for r in rows])),
                          float(np.median([r[1] for r in rows])), all(r[2] for r in rows))
                   for name, rows in samples.items()}
        ours_rk4 = medians.pop('ours rk4')[1]
        ours_implicit = medians.pop('ours implicit')[1]
        rk4_rounds = [r[1] for r in samples['ours rk4']]
        implicit_rounds = [r[1] for r in samples['ours implicit']]
        print(f'{model.name:>8} {len(model.tets):>6} {"ours rk4 / implicit":>28} '
              f'{"":>8} {ours_rk4:>6.2f} / {ours_implicit:<4.2f}')
        for name, (ms, ratio, ok) in medians.items():
            theirs = [r[1] for r in samples[name]]
            print(f'{model.name:>8} {len(model.tets):>6} {name:>28} {ms:>8.2f} {ratio:>13.2f} '
                  f'{paired_ratios(rk4_rounds, theirs):>13.2f}x '
                  f'{paired_ratios(implicit_rounds, theirs):>14.2f}x'
                  + ('' if ok else '  (blew up)'))


def run(args) -> int:
    folder = shared_mesh_folder(args.meshes, holding='bunny-5000.obj and dragon-5000.obj')
    if args.repeats < 3:
        raise DftcError('need --repeats >= 3')
    load = os.getloadavg()[0] if hasattr(os, 'getloadavg') else math.nan
    threads = os.environ.get('OPENBLAS_NUM_THREADS', 'unset')
    print(f'dftc bench fem: models from {folder}; load average {load:.2f} on '
          f'{os.cpu_count()} cores (figures are only comparable on a quiet machine); '
          f'OPENBLAS_NUM_THREADS={threads} (set 1 on a shared machine: the implicit '
          "integrator's sparse solve spins BLAS threads)")
    started = time.perf_counter()
    models = load_models(folder)
    for model in models:
        print(f'{model.name}: {model.dense.faces.shape[0]} dense faces, '
              f'{len(model.vertices)} coarse vertices ({len(model.surface)} on the surface), '
              f'{len(model.tets)} tets, extent {np.ptp(model.vertices, axis=0).max():.3f} m')
    force_throughput(models, args.repeats)
    integrator_speed(models, args.seconds)
    steering_speed(models, args.repeats)
    if not args.no_peers:
        peers(models, args.seconds)
    print(f'\nbench took {time.perf_counter() - started:.1f} s')
    return 0
