"""Through time: the paper's sequence tracking, the arm in real time and its policies, the
predictors, the live tracker."""
