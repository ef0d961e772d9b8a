"""A continuum run in a fresh process on a warm numba cache compiles nothing (any law)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

import granflow
from granflow.continuum.solver import ContinuumEngine
from granflow.hooks import MemoryHook

SHORT = ["protocol.strain=0.5", "protocol.record_profiles_at=[0, 0.5]", "engine.cells=20"]
PLUGIN = ["closure.law=darcy-reynolds-phi", "closure.alpha=1"]


def run(overrides):
    ContinuumEngine(granflow.load_scene("dilation", SHORT + overrides)).run(MemoryHook())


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
    run(overrides)  # compiled (or loaded) and cached everything the run needs
    code = COUNT_COMPILES.format(overrides=SHORT + overrides)
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    )
    assert out.stdout.strip() == "", f"compiled in a fresh process: {out.stdout}"
