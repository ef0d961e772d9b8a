"""Placeholder module; the continuum solver is being written (see issue 2)."""

from __future__ import annotations

from granflow.continuum.options import ContinuumOptions
from granflow.errors import SceneError
from granflow.solvers import Solver


class ContinuumSolver(Solver):
    name = "continuum"
    Options = ContinuumOptions
    sections = ("layer",)

    @classmethod
    def check_scene(cls, scene):
        if scene.layer is None:
            raise SceneError(
                "layer.height_over_a",
                "the initial layer height H_i/a (> 0) for the continuum solver",
                None,
            )

    def run(self, scene, hooks=()):
        raise NotImplementedError
