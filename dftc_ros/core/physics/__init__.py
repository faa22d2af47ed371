"""Stage 3, physics: materials, tetrahedral FEM, integrators, ground, deformable/rigid bodies."""
