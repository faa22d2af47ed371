# bunny_bunny: the paper's Table 1 interaction, two copies of bunny-5000 (the Stanford bunny,
# 5000 triangles, about 0.16 m long) pushed into each other.
# Mesh paths: ${DFTC_MESH_DIR} when that variable is set, else ../../shared/meshes. A relative
# path is resolved against the folder of this scene file (config/), so the default is
# shared/meshes beside the repository checkout (<checkout>/../shared/meshes). Point
# DFTC_MESH_DIR at any folder holding bunny-5000.obj to use your own copy.
name: bunny_bunny
description: bunny-5000 and bunny-5000 pushed into each other, as in the paper's Table 1
time_step: 0.001
duration: 1.0
gravity: [0.0, 0.0, 0.0]
contact: {stiffness: 400.0, damping: 1.0}
collision: {deadline: 0.001, budget_mode: wall, tree_update: heuristic, pairs: all}
objects:
  - name: first
    kind: deformable
    mesh: ${DFTC_MESH_DIR:-../../shared/meshes}/bunny-5000.obj
    scale: 1.0
    pose: {position: [-0.085, 0.0, 0.0]}
    velocity: {linear: [0.25, 0.0, 0.0]}
    material: {youngs_modulus: 5.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    sphere_tree: {branching: 8, depth: 3}
  - name: second
    kind: deformable
    mesh: ${DFTC_MESH_DIR:-../../shared/meshes}/bunny-5000.obj
    scale: 1.0
    pose: {position: [0.085, 0.01, 0.0], orientation: [0.0, 0.0, 1.0, 0.0]}
    velocity: {linear: [-0.25, 0.0, 0.0]}
    material: {youngs_modulus: 5.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    sphere_tree: {branching: 8, depth: 3}
