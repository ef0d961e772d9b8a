"""granflow.testing's contract checks over every registered law (built-ins and plugins)."""

import pytest

from granflow import registry, testing

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")


def _laws(kind):
    return sorted(registry.loadable(kind).items())


@pytest.mark.parametrize(("name", "cls"), _laws("rheology"))
def test_every_registered_rheology_honours_the_contract(name, cls):
    testing.check_rheology(cls())


@pytest.mark.parametrize(("name", "cls"), _laws("closure"))
def test_every_registered_closure_honours_the_contract(name, cls):
    testing.check_closure(cls())


@pytest.mark.parametrize(("name", "cls"), _laws("drag"))
def test_every_registered_drag_honours_the_contract(name, cls):
    testing.check_drag(cls())


@pytest.mark.parametrize(("name", "cls"), _laws("wall"))
def test_every_registered_wall_honours_the_contract(name, cls):
    testing.check_wall(cls())


def test_a_closure_with_a_wrong_derivative_fails_the_contract():
    from granflow.laws.closures import DarcyReynolds

    class Wrong(DarcyReynolds):
        def partials(self, phi, phidot, P, rheology):
            a, b, c = super().partials(phi, phidot, P, rheology)
            return a, b, 2 * c

    with pytest.raises(AssertionError, match="dF/dP"):
        testing.check_closure(Wrong())


def test_a_closure_without_a_steady_fixed_point_fails_the_contract():
    from granflow.laws.closures import DarcyReynolds

    class Shifted(DarcyReynolds):
        def residual(self, phi, phidot, P, rheology):
            return super().residual(phi, phidot, P, rheology) + 1e-3

    with pytest.raises(AssertionError, match="steady state"):
        testing.check_closure(Shifted())


def test_a_closure_that_drives_phi_away_from_the_steady_state_fails_the_contract():
    from granflow.laws.closures import DarcyReynolds

    class Unstable(DarcyReynolds):
        def residual(self, phi, phidot, P, rheology):
            return self.gamma0 * phidot - (phi - rheology.phi_ss_of_P(P))

        def partials(self, phi, phidot, P, rheology):
            a, b, c = super().partials(phi, phidot, P, rheology)
            return -a, b, -c

    with pytest.raises(AssertionError, match="relaxes towards phi_SS"):
        testing.check_closure(Unstable())
