# crowd: 32 soft blobs dropped in two layers onto the ground, where they pile up and press
# on each other: many objects, many pairs (496 allowed, the broad phase rules most out), one
# shared deadline. Every blob is the same procedural shape (one preparation, the others hit the
# prepare cache); only poses differ. The sphere trees are light (k-means, 8-ary, 2 levels below
# the root) so the scene prepares in seconds. `dftc demo --scene crowd` runs it.
name: crowd
description: 32 soft blobs fall in two layers onto the ground and pile up
time_step: 0.001
duration: 0.3
gravity: [0.0, 0.0, -9.81]
ground: {height: 0.0, stiffness: 2.0e3, damping: 0.5}   # per coarse vertex
contact: {stiffness: 400.0, damping: 1.0}
collision: {deadline: 0.001, budget_mode: wall, tree_update: heuristic, pairs: all}
objects:
  - name: blob_00
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [-0.1110, -0.1110, 0.0360],
           orientation: [-0.001480, 0.226730, 0.160724, 0.960604]}
    velocity: {linear: [0.0, 0.0, 0.0]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_01
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [-0.1110, -0.0370, 0.0360],
           orientation: [0.137700, -0.102550, -0.053332, 0.983706]}
    velocity: {linear: [0.0, 0.0, 0.0]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_02
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [-0.1110, 0.0370, 0.0360],
           orientation: [-0.080603, 0.747117, -0.016418, 0.659583]}
    velocity: {linear: [0.0, 0.0, 0.0]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_03
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [-0.1110, 0.1110, 0.0360],
           orientation: [-0.589182, 0.045347, -0.279654, 0.756705]}
    velocity: {linear: [0.0, 0.0, 0.0]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_04
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [-0.0370, -0.1110, 0.0360],
           orientation: [0.198365, 0.212344, -0.012941, 0.956762]}
    velocity: {linear: [0.0, 0.0, 0.0]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_05
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [-0.0370, -0.0370, 0.0360],
           orientation: [0.723106, -0.378543, -0.546676, 0.186996]}
    velocity: {linear: [0.0, 0.0, 0.0]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_06
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [-0.0370, 0.0370, 0.0360],
           orientation: [-0.663138, -0.650967, -0.310375, 0.200394]}
    velocity: {linear: [0.0, 0.0, 0.0]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_07
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [-0.0370, 0.1110, 0.0360],
           orientation: [0.338307, -0.704617, 0.363574, 0.506830]}
    velocity: {linear: [0.0, 0.0, 0.0]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_08
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [0.0370, -0.1110, 0.0360],
           orientation: [-0.347471, -0.859764, -0.091805, 0.362824]}
    velocity: {linear: [0.0, 0.0, 0.0]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_09
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [0.0370, -0.0370, 0.0360],
           orientation: [0.269517, -0.751408, 0.131983, 0.587645]}
    velocity: {linear: [0.0, 0.0, 0.0]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_10
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [0.0370, 0.0370, 0.0360],
           orientation: [0.324744, -0.455508, 0.756765, 0.338172]}
    velocity: {linear: [0.0, 0.0, 0.0]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_11
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [0.0370, 0.1110, 0.0360],
           orientation: [0.568802, 0.586879, -0.374556, 0.437887]}
    velocity: {linear: [0.0, 0.0, 0.0]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_12
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [0.1110, -0.1110, 0.0360],
           orientation: [-0.197884, 0.313888, -0.216358, 0.903053]}
    velocity: {linear: [0.0, 0.0, 0.0]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_13
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [0.1110, -0.0370, 0.0360],
           orientation: [0.400055, -0.222222, 0.502897, 0.733258]}
    velocity: {linear: [0.0, 0.0, 0.0]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_14
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [0.1110, 0.0370, 0.0360],
           orientation: [0.071550, 0.077280, 0.072727, 0.991776]}
    velocity: {linear: [0.0, 0.0, 0.0]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_15
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [0.1110, 0.1110, 0.0360],
           orientation: [0.259567, 0.002911, 0.842279, 0.472421]}
    velocity: {linear: [0.0, 0.0, 0.0]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_16
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [-0.0910, -0.0910, 0.1050],
           orientation: [-0.844312, -0.479463, 0.202528, 0.127415]}
    velocity: {linear: [0.0, 0.0, -0.3]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_17
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [-0.0910, -0.0170, 0.1050],
           orientation: [-0.584018, -0.715963, -0.120175, 0.363150]}
    velocity: {linear: [0.0, 0.0, -0.3]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_18
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [-0.0910, 0.0570, 0.1050],
           orientation: [-0.034608, 0.472244, 0.864376, 0.169241]}
    velocity: {linear: [0.0, 0.0, -0.3]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_19
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [-0.0910, 0.1310, 0.1050],
           orientation: [0.104038, -0.185973, -0.199746, 0.956395]}
    velocity: {linear: [0.0, 0.0, -0.3]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_20
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [-0.0170, -0.0910, 0.1050],
           orientation: [0.511917, 0.559346, 0.456524, 0.465466]}
    velocity: {linear: [0.0, 0.0, -0.3]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_21
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [-0.0170, -0.0170, 0.1050],
           orientation: [0.369401, -0.799254, -0.334888, 0.335539]}
    velocity: {linear: [0.0, 0.0, -0.3]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_22
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [-0.0170, 0.0570, 0.1050],
           orientation: [0.296429, -0.751213, 0.582781, 0.090413]}
    velocity: {linear: [0.0, 0.0, -0.3]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_23
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [-0.0170, 0.1310, 0.1050],
           orientation: [-0.047379, 0.055817, 0.152809, 0.985540]}
    velocity: {linear: [0.0, 0.0, -0.3]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_24
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [0.0570, -0.0910, 0.1050],
           orientation: [0.746880, 0.058317, -0.581572, 0.317086]}
    velocity: {linear: [0.0, 0.0, -0.3]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_25
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [0.0570, -0.0170, 0.1050],
           orientation: [-0.424446, -0.125755, 0.035323, 0.895982]}
    velocity: {linear: [0.0, 0.0, -0.3]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_26
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [0.0570, 0.0570, 0.1050],
           orientation: [-0.100976, -0.045180, 0.014894, 0.993751]}
    velocity: {linear: [0.0, 0.0, -0.3]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_27
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [0.0570, 0.1310, 0.1050],
           orientation: [-0.037657, -0.393219, 0.814737, 0.424459]}
    velocity: {linear: [0.0, 0.0, -0.3]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_28
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [0.1310, -0.0910, 0.1050],
           orientation: [-0.139808, 0.209200, -0.643388, 0.723008]}
    velocity: {linear: [0.0, 0.0, -0.3]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_29
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [0.1310, -0.0170, 0.1050],
           orientation: [0.131822, 0.266450, -0.011807, 0.954719]}
    velocity: {linear: [0.0, 0.0, -0.3]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_30
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [0.1310, 0.0570, 0.1050],
           orientation: [0.185697, 0.157916, -0.181703, 0.952661]}
    velocity: {linear: [0.0, 0.0, -0.3]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
  - name: blob_31
    kind: deformable
    shape: {type: blob, radius: 0.03, noise: 0.2, seed: 7, subdivisions: 3}
    pose: {position: [0.1310, 0.1310, 0.1050],
           orientation: [0.150125, -0.057289, 0.873134, 0.460236]}
    velocity: {linear: [0.0, 0.0, -0.3]}
    material: {youngs_modulus: 3.0e4, poisson_ratio: 0.3, density: 1000.0, damping_psi: 2.0}
    coarse: {target_faces: 120}
    sphere_tree: {method: kmeans, branching: 8, depth: 2, surface_samples: 3000}
