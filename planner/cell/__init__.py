"""The workcell: the scene spec, the UR10 (mount, IK, sigma_jt), motion timing and swept volumes."""
