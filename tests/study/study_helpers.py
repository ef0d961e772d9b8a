"""Helpers of the study tests (imported by name: the conftest puts this folder on the
path)."""

from __future__ import annotations

import math

import numpy as np

import granflow

#: a short, coarse continuum step: each run takes a few milliseconds
SMALL = (
    "engine.cells=24",
    "protocol.strain=2",
    "protocol.record_profiles_at=[0, 0.01, 0.1, 0.5, 1, 2]",
    "protocol.records_per_decade=10",
    "layer.height_over_a=10",
)
STEPS = {
    "dilation": ("dilation", ()),
    "compaction": ("compaction", ("protocol.J_initial=1e-2", "protocol.J_final=1e-3")),
}


def fake_state(H: float, n_mobile: int = 40, width: float = 20.0, top=None):
    """A particle state dict with what :func:`granflow.particles.measure.state_summary`
    reads: ``layout``, ``width``, ``radii`` (mobile, bottom wall, top wall), ``wall``,
    ``prm``."""
    from granflow.particles import stepper

    top = np.array([0.833, 1.167] * 5) if top is None else np.asarray(top, float)
    bottom = np.array([0.833, 1.167] * 5)
    radii = np.concatenate([np.ones(n_mobile), bottom, top])
    wall = np.zeros(stepper.WALL_STATE_SIZE)
    wall[stepper.W_H] = H
    prm = np.zeros(stepper.PARAM_SIZE)
    prm[stepper.P_KN] = 1e4
    layout = np.array([n_mobile, bottom.size, top.size], dtype=np.int64)
    return {"layout": layout, "width": float(width), "radii": radii, "wall": wall, "prm": prm}


def particle_scene_dict(*overrides: str) -> dict:
    """The resolved ``particles-dilation`` scene (short protocol), as a store keeps it."""
    scene = granflow.load_scene(
        "particles-dilation",
        [
            "protocol.strain=2",
            "protocol.record_profiles_at=[0, 0.01, 0.1, 0.5, 1, 2]",
            "protocol.records_per_decade=10",
            "particles.count=150",
            "particles.width_over_a=20",
            *overrides,
        ],
    )
    return scene.to_dict()


def ar1(rng, n: int, sigma: float, rho: float) -> np.ndarray:
    """A stationary AR(1) series of standard deviation ``sigma`` and lag-one correlation
    ``rho`` (integrated correlation time ``(1 + rho) / (2 (1 - rho))`` samples)."""
    x = np.empty(n)
    x[0] = rng.normal(0.0, sigma)
    s = sigma * math.sqrt(1.0 - rho * rho)
    for i in range(1, n):
        x[i] = rho * x[i - 1] + rng.normal(0.0, s)
    return x
