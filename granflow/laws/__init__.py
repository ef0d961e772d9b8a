"""The laws both engines share: rheology, closures, drags and walls.

Nothing here imports an engine. Every law is an attrs class whose fields are its scene
parameters; :class:`granflow.laws.base.Law` builds one from a scene table and back.
"""

from granflow.laws.base import Law
from granflow.laws.closures import Closure
from granflow.laws.drags import Drag
from granflow.laws.rheology import SteadyRheology
from granflow.laws.walls import Wall

__all__ = ["Closure", "Drag", "Law", "SteadyRheology", "Wall"]
