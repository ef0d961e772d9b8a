"""The numba DEM engine: bidisperse disks between frozen-particle walls.

Modules: :mod:`~granflow.particles.config` (scene sections), :mod:`~.packing` (initial
states), :mod:`~.cells` (pair lists), :mod:`~.forces` (contact kernels),
:mod:`~.lubrication` (pair resistances and stresslets), :mod:`~.resistance` (velocity solve:
drag only, and the lubricated system's object layer), :mod:`~.assembly` (that system's
``A x = b``), :mod:`~.sparse_linalg` (CSR product, ``L D L^T``, conjugate gradient),
:mod:`~.direct_solvers` (the object layer's direct backends), :mod:`~.lubricated_solve` (the
time loop's lubricated solve, in numba), :mod:`~.contact_stiffness` (the springs' stiffness in
that system), :mod:`~.step_loop` (the one time-step loop of every scheme), :mod:`~.stepper`
(the drag-only scheme and the stages the schemes share), :mod:`~.stepper_lubricated`
(lubricated Heun steps, explicit springs), :mod:`~.stepper_implicit` (lubricated ROS2 steps,
implicit springs), :mod:`~.controller` (time-step bound and "auto" stiffness),
:mod:`~.measure` and :mod:`~.wall_stress` (stresses and profiles), :mod:`~.snapshots`
(per-disk snapshots), :mod:`~.solver` (the engine and the registered solver).
"""
