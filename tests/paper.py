"""The paper's numbers that tests check against (Ahn et al., Table I)."""

TABLE_I = [
    # arm speed [m/s], height = stationary range [m], flight time [s], predicted range [m]
    (0.2, 0.30, 0.495, 0.399),
    (0.2, 0.40, 0.571, 0.514),
    (0.2, 0.50, 0.639, 0.628),
    (0.0, 0.50, 0.639, 0.500),
    (0.2, 0.50, 0.639, 0.628),
    (0.5, 0.50, 0.639, 0.819),
    (1.0, 0.50, 0.639, 1.139),
]
