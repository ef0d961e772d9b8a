"""The numba DEM engine: bidisperse disks between frozen-particle walls.

Modules: :mod:`~granflow.particles.config` (scene sections), :mod:`~.packing` (initial
states), :mod:`~.cells` (pair lists), :mod:`~.forces` (contact kernels),
:mod:`~.lubrication` (pair resistances and stresslets), :mod:`~.resistance` (velocity solve:
drag only, or the sparse lubricated system), :mod:`~.contact_stiffness` (the springs'
stiffness in that system), :mod:`~.stepper` (the drag-only time-step kernel and the stages the
kernels share), :mod:`~.stepper_lubricated` (lubricated Heun steps, explicit springs),
:mod:`~.stepper_implicit` (lubricated ROS2 steps, implicit springs), :mod:`~.measure` and
:mod:`~.wall_stress` (stresses and profiles), :mod:`~.solver` (the registered solver).
"""
