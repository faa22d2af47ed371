# A kinematic rigid tool (a capsule, think gripper finger or surgical probe) presses into a
# soft block resting on the ground. Over ROS the tool follows geometry_msgs/PoseStamped on
# /tool/pose_command; without a publisher it follows the scripted motion below.
name: tool_press
description: kinematic capsule tool pressed into a soft block on the ground
time_step: 0.001
duration: 2.0
gravity: [0.0, 0.0, -9.81]
ground: {height: 0.0, stiffness: 2.0e3, damping: 0.5}   # per coarse vertex: soft enough for 1 ms steps
contact: {stiffness: auto, damping: auto}   # from the materials and masses (was 800 N/m)
collision: {deadline: 0.001, budget_mode: wall, tree_update: heuristic, pairs: [[tool, block]]}
# Sphere trees with fewer samples than the builder's defaults: the smooth capsule and the box
# build in about 15 s each instead of 30-80 s (see config/default.yaml).
objects:
  - name: block
    kind: deformable
    shape: {type: box, extents: [0.12, 0.12, 0.06], resolution: 0.015}
    pose: {position: [0.0, 0.0, 0.03]}
    material: {youngs_modulus: 2.0e4, poisson_ratio: 0.35, density: 800.0, damping_psi: 2.0}
    coarse: {target_faces: 600}   # the 512-triangle box surface is used as it is
    fixed_below: 0.002        # coarse vertices with world z below 2 mm are held in place
    sphere_tree: {branching: 8, depth: 3, surface_samples: 6000, medial_samples: 1000,
                  adaptive_rounds: 1}
  - name: tool
    kind: kinematic
    shape: {type: capsule, radius: 0.01, length: 0.06, sections: 16}
    pose: {position: [0.0, 0.0, 0.105]}
    motion: {linear: [0.0, 0.0, -0.02], start: 0.2, stop: 1.4}
    coarse: {target_faces: 200}
    sphere_tree: {branching: 8, depth: 3, surface_samples: 6000, medial_samples: 1000,
                  adaptive_rounds: 1}
