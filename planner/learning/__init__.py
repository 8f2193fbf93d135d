"""The weights and the supervisor: the prescribed score, training and cross-validation, the
readings of eqs. 13-14, labels, evaluation."""
