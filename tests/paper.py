"""The paper's numbers that tests check against (Ahn et al., Table I), from the package's one copy of its tables
(flickctl/data/paper/, read by flickctl.support.paper)."""

from flickctl.support.paper import table1

TABLE_I = [
    # arm speed [m/s], height = stationary range [m], flight time [s], predicted range [m]
    (v, h, t, r) for v, h, t, r, _, _ in table1()
]
