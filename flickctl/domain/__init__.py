"""The domain: the cell's vocabulary and physics, free of any backend or service (profile, units, ballistics,
kinematics, the scoop pre-check, outcomes), the backend port (:mod:`.port`) and the finger-model protocol
(:mod:`.finger_model`). It imports nothing from the layers above it nor from the adapters."""
