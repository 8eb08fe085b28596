"""Files the core writes for users: completion results (objects, meshes, grids, preview)."""
