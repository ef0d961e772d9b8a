"""A continuum run in a fresh process on a warm numba cache compiles nothing (any law)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

SHORT = ["protocol.strain=0.5", "protocol.record_profiles_at=[0, 0.5]", "engine.cells=20"]
PLUGIN = ["closure.law=darcy-reynolds-phi", "closure.alpha=1"]


COUNT_COMPILES = """
import sys
from numba.core import event
compiled = []
class Count(event.Listener):
    def on_start(self, ev):
        compiled.append(ev.data["dispatcher"].py_func.__qualname__)
    def on_end(self, ev):
        pass
event.register("numba:compile", Count())
import granflow
from granflow.continuum.solver import ContinuumEngine
from granflow.hooks import MemoryHook
ContinuumEngine(granflow.load_scene("dilation", {overrides!r})).run(MemoryHook())
print(" ".join(compiled))
"""


@pytest.mark.parametrize("overrides", [[], PLUGIN], ids=["darcy-reynolds", "plugin closure"])
def test_a_second_fresh_process_compiles_nothing(overrides):
    if overrides:
        pytest.importorskip("granflow_gamma0_phi")
    code = COUNT_COMPILES.format(overrides=SHORT + overrides)
    env = dict(os.environ, PYTHONWARNINGS="ignore")

    def fresh_process() -> str:
        out = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
        )
        return out.stdout.strip()

    fresh_process()  # compiles (or loads) and caches everything the run needs
    compiled = fresh_process()
    assert compiled == "", f"compiled in a fresh process: {compiled}"
