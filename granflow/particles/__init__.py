"""The numba DEM engine: bidisperse disks between frozen-particle walls (issue 3).

Modules: :mod:`~granflow.particles.config` (scene sections), :mod:`~.packing` (initial
states), :mod:`~.cells` (pair lists), :mod:`~.forces` (contact kernels),
:mod:`~.resistance` (velocity solve), :mod:`~.stepper` (time-step kernel),
:mod:`~.measure` (stresses and profiles), :mod:`~.solver` (the registered solver).
"""
