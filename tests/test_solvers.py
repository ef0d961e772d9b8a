"""The Solver contract: the options of run() and which of them a solver honours."""

import inspect

import pytest

from granflow.continuum.solver import ContinuumSolver
from granflow.errors import SolverError
from granflow.particles.solver import ParticleSolver
from granflow.solvers import RUN_OPTIONS, Solver


@pytest.mark.parametrize("engine", [ContinuumSolver, ParticleSolver])
def test_both_engines_take_every_run_option_of_the_base_class(engine):
    params = inspect.signature(engine.run).parameters
    assert all(params[name].kind is inspect.Parameter.KEYWORD_ONLY for name in RUN_OPTIONS)


def test_the_particle_engine_honours_resume_quick_and_member():
    assert all(ParticleSolver.accepts(name) for name in RUN_OPTIONS)


def test_the_continuum_engine_honours_quick_alone_and_refuses_a_resume():
    assert ContinuumSolver.accepts("quick")
    assert not ContinuumSolver.accepts("resume") and not ContinuumSolver.accepts("member")
    with pytest.raises(SolverError, match="does not support resume"):
        ContinuumSolver().run(None, (), resume={})


def test_a_solver_written_before_takes_honours_the_parameters_of_its_run():
    class Old(Solver):
        def run(self, scene, hooks=(), resume=None):
            pass

    class Older(Old):
        pass

    class Forwarding(Old):
        def run(self, scene, hooks=(), **options):
            pass

    assert Old.takes == {"resume"} and Older.takes == {"resume"}
    assert Old.accepts("resume") and not Old.accepts("member")
    assert Forwarding.takes is None and Forwarding.accepts("member")
