"""Stage 1, dense meshes: loading, validation, safe repairs, procedural shapes."""
