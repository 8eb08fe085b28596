"""Synthetic scenes: procedural rooms and ray-cast RGB-D frames."""
