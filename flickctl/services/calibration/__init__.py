"""Calibration: flick data, the learned finger model (planner step 1), learning curves and the finger's scale."""
