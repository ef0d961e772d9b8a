"""The 1-D two-phase continuum engine (Lagrangian particle-content grid, implicit DAE solver)."""
