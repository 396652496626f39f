"""The world: obstacles, bounds and exact edge checks (`geometry`), polynomial trajectories
and their Bernstein bounds (`polynomial`, `bernstein`), nearest neighbours (`nearest`)."""
