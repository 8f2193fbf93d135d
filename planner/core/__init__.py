"""The paper's core: the view dome, the voxel grid, occluders projected onto the dome, the
objective and the one-frame decision (secs. 4-6)."""
