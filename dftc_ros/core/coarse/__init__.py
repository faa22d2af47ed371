"""Stage 2, the coarse model: tetrahedralization and the bindings that steer the dense mesh."""
