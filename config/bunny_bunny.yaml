# bunny_bunny: the paper's Table 1 interaction, bunny-5000 against bunny-5000 (Stanford models).
# The mesh folder defaults to the shared models beside the repository; point DFTC_MESH_DIR at
# another folder holding bunny-5000.obj and bunny-5000.obj to use your own copy.
# The dragon file is about 1 m long and the bunny 0.16 m: the dragon is scaled to 0.2 m.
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
