# Default scene: two soft blobs fly at each other in free space, collide and bounce apart.
# Procedural shapes only, so it runs on a fresh clone with no model files.
# Every key is documented in dftc_ros/core/scene.py; unknown keys are errors.
name: default
description: two deformable blobs that meet head-on and separate
time_step: 0.001          # s per physics cycle (the FEM substeps below its stable step)
duration: 1.5             # s simulated by `dftc demo`
gravity: [0.0, 0.0, 0.0]  # m/s^2: free space, so the contact is the only interaction
contact:
  stiffness: 400.0        # N/m per contact sphere pair (Eq. 11 penalty)
  damping: 1.0            # N s/m along the contact normal (>= 2 x stiffness x time_step)
collision:
  deadline: 0.001         # s per collision query (time-critical traversal budget)
  budget_mode: wall       # wall: seconds; tests: deterministic sphere-test count
  tree_update: heuristic  # the paper's sphere update; conservative always covers the surface
  pairs: all
# The sphere trees use fewer samples than the builder's defaults (20000 / 4000 / 3 rounds):
# on a smooth, nearly convex blob every medial sphere is large, and the default build takes
# about two minutes per blob; these settings take about 20 s, with leaf fit errors of about
# 0.4 mm on a 50 mm blob.
objects:
  - name: blob_left
    kind: deformable
    shape: {type: blob, radius: 0.05, noise: 0.2, seed: 1, subdivisions: 4}
    pose: {position: [-0.065, 0.0, 0.0], orientation: [0.0, 0.0, 0.0, 1.0]}
    velocity: {linear: [0.4, 0.0, 0.0]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0,
               damping_psi: 2.0}
    integrator: rk4
    coarse: {target_faces: 300}
    sphere_tree: {branching: 8, depth: 3, surface_samples: 6000, medial_samples: 1000,
                  adaptive_rounds: 1}
  - name: blob_right
    kind: deformable
    shape: {type: blob, radius: 0.05, noise: 0.2, seed: 2, subdivisions: 4}
    pose: {position: [0.065, 0.005, 0.0], orientation: [0.0, 0.0, 0.3826834, 0.9238795]}
    velocity: {linear: [-0.4, 0.0, 0.0]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0,
               damping_psi: 2.0}
    integrator: rk4
    coarse: {target_faces: 300}
    sphere_tree: {branching: 8, depth: 3, surface_samples: 6000, medial_samples: 1000,
                  adaptive_rounds: 1}
