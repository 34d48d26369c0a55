"""The simulated cell: the pybullet plant and its noise model (pybullet is imported only when a plant connects)."""
