"""Stage 5, collision: time-critical traversal, broad phase, penalty response, exact contact."""
