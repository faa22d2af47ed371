"""Sphere trees: construction, flat layout, updates from the coarse mesh (paper Sec. 4)."""
