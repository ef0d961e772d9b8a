"""The :class:`Solver` base class: an engine that advances a scene and calls its hooks."""

from __future__ import annotations

import abc
from collections.abc import Sequence
from typing import TYPE_CHECKING, ClassVar

if TYPE_CHECKING:
    from granflow.runs.hooks import Hook
    from granflow.scene import Scene


class Solver(abc.ABC):
    """An engine: ``run(scene, hooks)`` advances the state and calls the hooks at record points.

    A solver knows nothing of zarr, files or progress bars: the run-store writer, the
    checkpoint writer and the progress bar are hooks (:mod:`granflow.runs.hooks`).
    """

    name: ClassVar[str] = ""

    @abc.abstractmethod
    def run(self, scene: Scene, hooks: Sequence[Hook] = ()) -> None:
        """Run ``scene`` to its final strain, calling ``hooks`` at every record point."""
