"""The :class:`Solver` base class: an engine that advances a scene and calls its hooks."""

from __future__ import annotations

import abc
from collections.abc import Sequence
from typing import TYPE_CHECKING, ClassVar

if TYPE_CHECKING:
    from granflow.hooks import Hook
    from granflow.scene import Scene


class Solver(abc.ABC):
    """An engine: ``run(scene, hooks)`` advances the state and calls the hooks at record points.

    A solver knows nothing of zarr, files or progress bars: the run-store writer, the
    checkpoint writer and the progress bar are hooks (:mod:`granflow.hooks`).
    """

    name: ClassVar[str] = ""
    #: attrs class of the solver's ``[engine]`` options (built with ``Options.from_table``),
    #: or None if it takes none beside ``solver``
    Options: ClassVar[type | None] = None
    #: geometry sections of the scene the solver reads (``"layer"`` for the continuum)
    sections: ClassVar[tuple[str, ...]] = ()
    #: attrs class built from the scene's ``[particles]`` table, if the solver uses it
    particle_section: ClassVar[type | None] = None

    @classmethod
    def check_scene(cls, scene: Scene) -> None:
        """Checks across sections, called by :func:`granflow.load_scene`; raise
        :class:`~granflow.errors.SceneError` naming the key. The default checks nothing."""

    @abc.abstractmethod
    def run(self, scene: Scene, hooks: Sequence[Hook] = ()) -> None:
        """Run ``scene`` to its final strain, calling ``hooks`` at every record point."""
