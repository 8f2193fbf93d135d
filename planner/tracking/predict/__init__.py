"""Predictors of occlusion for the look-ahead policy: cluster tracks, moving fronts, the learned hazard."""
