"""DNBV planner: the pure algorithm of Maniatis et al. (3DV 2017). Never imports viser or dnbv_viz."""
