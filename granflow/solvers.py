"""The :class:`Solver` base class: an engine that advances a scene and calls its hooks."""

from __future__ import annotations

import abc
import inspect
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, ClassVar

if TYPE_CHECKING:
    from granflow.hooks import Hook
    from granflow.scene import Scene

#: the options of :meth:`Solver.run` beside the scene and its hooks
RUN_OPTIONS = ("resume", "quick", "member")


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
    #: the keyword options of :meth:`run` the solver honours (:data:`RUN_OPTIONS`, and any
    #: of its own), or None for any (a ``run(..., **options)`` that passes them on): the
    #: runners refuse, before anything starts, a ``--resume`` or realisations run one at a
    #: time that it does not honour. A class that does not set it has the parameters of its
    #: own ``run`` after ``scene`` and ``hooks`` (the contract of solvers written before
    #: ``takes``), or its base's when it defines no ``run``.
    takes: ClassVar[frozenset[str] | None] = frozenset()

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "takes" not in cls.__dict__ and "run" in cls.__dict__:
            params = list(inspect.signature(cls.run).parameters.values())[3:]
            if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params):
                cls.takes = None
            else:
                cls.takes = frozenset(p.name for p in params)

    @classmethod
    def accepts(cls, option: str) -> bool:
        """Whether :meth:`run` honours the keyword option ``option`` (:attr:`takes`)."""
        return cls.takes is None or option in cls.takes

    @classmethod
    def check_scene(cls, scene: Scene) -> None:
        """Checks across sections, called by :func:`granflow.load_scene`; raise
        :class:`~granflow.errors.SceneError` naming the key. The default checks nothing."""

    @abc.abstractmethod
    def run(
        self,
        scene: Scene,
        hooks: Sequence[Hook] = (),
        *,
        resume: dict | None = None,
        quick: bool = False,
        member: int | None = None,
    ) -> None:
        """Run ``scene`` to its final strain, calling ``hooks`` at every record point.

        The runners pass an option only when it is set (not None or False), and only one
        that the solver :meth:`accepts`.

        Parameters
        ----------
        scene : Scene
            The loaded scene.
        hooks : sequence of Hook
            Called at the record points (:mod:`granflow.hooks`).
        resume : dict, optional
            A checkpoint the solver wrote through ``Hook.checkpoint``, to continue from (for
            a run with realisations, ``{"members": {k: checkpoint or None}, "member_status":
            {k: status}}``, as the run store gives it). Only for a solver that ``takes``
            ``"resume"``.
        quick : bool
            Run a reduced size of the scene (tests and demos).
        member : int, optional
            Run only realisation ``member`` of the scene (seed ``particles.seed + member``)
            on ``hooks``: a sweep's task. Only for a solver that ``takes`` ``"member"``.
        """
