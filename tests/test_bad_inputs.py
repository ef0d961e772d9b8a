"""The bad-input suite: every hostile input of the reliability issue (items 7-10 and 13), one
row each, gives the right exit code and one line ``granflow: error: ...`` naming the key: no
traceback, no hang, no silent wrong result.

A row is the CLI arguments (and, where needed, the scene file's bytes or an installed fake
distribution), the expected exit code and a fragment the message must hold (for exit 0, a
fragment the output must hold). Most rows run in-process through
:func:`granflow.cli.main`; the rows marked ``process`` also run as the ``granflow`` command,
for the exit status and the absence of a traceback; Ctrl-C during the imports is a process
row only.

Re-measure the counts (against any granflow on the path) with::

    python tests/test_bad_inputs.py        # prints: cases, ok, tracebacks, wrong

Exit codes: 2 a bad input, 3 a broken plugin (or a solver that cannot go on), 130 Ctrl-C.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import os
import signal
import subprocess
import sys
import textwrap
import time
import traceback
import warnings
from pathlib import Path

import pytest

BIG = "1" + "0" * 400  # a 400-digit integer
DEEP = "[" * 2000 + "]" * 2000  # a 2000-deep nested TOML list


def _scene(**sections) -> bytes:
    return "\n".join(f"[{k}]\n{v}" for k, v in sections.items()).encode()


@dataclasses.dataclass(frozen=True)
class Case:
    id: str
    argv: tuple[str, ...]
    code: int
    fragment: str  # in the error line (or, for exit 0, in stdout)
    scene: bytes | None = None  # written to {scene}
    setup: str = ""  # fake distributions installed first (see SETUPS)
    process: bool = False  # also run as the granflow command
    absent: str = ""  # must not be in the message or output
    memory: bool = False  # needs the machine's memory fixed (in-process only)


def _set(key, value, cmd="show", scene="dilation", **kw):
    return Case(f"{key}={value[:24]}", (cmd, scene, "--set", f"{key}={value}"), 2, key, **kw)


CASES = [
    # 7. unit strings pint misreads
    _set("suspension.fluid_viscosity", "1,5 mPa*s"),
    _set("protocol.shear_rate", "2,5 1/s"),
    _set("suspension.fluid_viscosity", "1 mPa*s; 3"),
    _set("suspension.fluid_viscosity", "1, 2 Pa*s"),
    Case(
        "fluid_viscosity=[1, 2] Pa*s in a file",
        ("show", "{scene}"),
        2,
        "suspension.fluid_viscosity",
        scene=_scene(
            suspension='fluid_viscosity = "[1, 2] Pa*s"', protocol="J_initial = 1e-3\nJ_final = 0.1"
        ),
    ),
    _set("suspension.fluid_viscosity", "1 2 mPa*s"),
    # 8. tracebacks instead of the one-line error
    Case(
        "utf-16 scene",
        ("show", "{scene}"),
        2,
        "UTF-16",
        scene='title = "x"\n'.encode("utf-16"),
        process=True,
    ),
    Case(
        "latin-1 scene",
        ("show", "{scene}"),
        2,
        "not UTF-8",
        scene='title = "café"\n'.encode("latin-1"),
    ),
    _set("protocol.strain", BIG, process=True),
    _set("rheology.K", BIG),
    _set("suspension.fluid_viscosity", f"{BIG} mPa*s"),
    _set("particles.count", BIG, scene="particles-dilation"),
    Case(
        "2000-deep list in a file",
        ("show", "{scene}"),
        2,
        "nested too deeply",
        scene=_scene(protocol=f"record_profiles_at = {DEEP}"),
        process=True,
    ),
    _set("protocol.record_profiles_at", DEEP),
    _set("particles.count", "1000000000", scene="particles-dilation", memory=True),
    _set("particles.count", "1e30", scene="particles-dilation"),
    Case(
        "plugin raising when built",
        ("show", "dilation", "--set", "closure.law=exploding"),
        3,
        "granflow-fake",
        setup="plugin",
        process=True,
    ),
    Case(
        "plugin not a class",
        ("show", "dilation", "--set", "closure.law=not-a-class"),
        3,
        "granflow-fake",
        setup="plugin",
    ),
    Case(
        "plugin of the wrong kind",
        ("show", "dilation", "--set", "closure.law=wrong-kind"),
        3,
        "a drag, not a closure",
        setup="plugin",
    ),
    Case(
        "plugin solver options raising",
        ("show", "dilation", "--set", "engine.solver=exploding"),
        3,
        "granflow-fake",
        setup="plugin",
    ),
    # 9. no upper bounds
    _set("protocol.records_per_decade", "100000000", memory=True),
    _set("protocol.records_per_decade", "100000000", cmd="run", memory=True),
    _set("engine.cells", "1000000000", memory=True),
    _set("particles.count", "1000000000", cmd="run", scene="particles-dilation", memory=True),
    _set("particles.stiffness", "inf", scene="particles-dilation"),
    # 10. shadowing built-ins
    Case(
        "second granflow metadata first on the path",
        ("show", "dilation"),
        0,
        'law = "darcy-reynolds"\ngamma0 = 0.48',
        setup="impostor",
        process=True,
    ),
    Case(
        "entry point aliasing a built-in",
        ("show", "dilation", "--set", "closure.law=my-dr"),
        0,
        'law = "darcy-reynolds"',
        setup="alias",
        absent='law = "my-dr"',
    ),
    # 13. misleading messages
    Case("scene /dev/null", ("show", "/dev/null"), 2, "character device", absent="directory"),
    Case("scene ''", ("show", ""), 2, "empty name", absent="directory"),
    Case("-o /dev/null", ("run", "dilation", "-o", "/dev/null"), 2, "-o '/dev/null' is a"),
    Case("-o ''", ("run", "dilation", "--quiet", "-o", ""), 2, "-o '': expected a path"),
    Case("plot -o ''", ("plot", "x.zarr", "-o", ""), 2, "-o '': expected a path"),
    Case("--resume ''", ("run", "--resume", ""), 2, "--resume '': expected a path"),
    _set("protocol.pressure_final", "1e-30 N/m", absent="J_final"),
]

#: the Ctrl-C row (process only): SIGINT at these times after the imports have begun
CTRL_C_DELAYS = (0.0, 0.2, 0.45)

PLUGIN_MODULE = """
    import attrs
    from granflow.continuum.solver import ContinuumSolver
    from granflow.laws.closures import SteadyState
    from granflow.laws.drags import Stokes


    @attrs.frozen
    class Exploding(SteadyState):
        def __attrs_post_init__(self):
            raise ZeroDivisionError("the plugin divides by zero")


    @attrs.frozen
    class MyDrag(Stokes):
        pass


    def not_a_class(**kwargs):
        return None


    class ExplodingOptions:
        @classmethod
        def from_table(cls, table, section, extra_keys=()):
            raise KeyError("no such option table")


    class ExplodingSolver(ContinuumSolver):
        Options = ExplodingOptions
"""

#: fake distributions: {setup: [(name, version, {group: {entry: value}})]}
SETUPS = {
    "plugin": [
        (
            "granflow-fake",
            "0.1",
            {
                "granflow.closures": {
                    "exploding": "granflow_fake_plugin:Exploding",
                    "not-a-class": "granflow_fake_plugin:not_a_class",
                    "wrong-kind": "granflow_fake_plugin:MyDrag",
                },
                "granflow.solvers": {"exploding": "granflow_fake_plugin:ExplodingSolver"},
            },
        )
    ],
    "impostor": [
        (
            "granflow",
            "9.9",
            {"granflow.closures": {"darcy-reynolds": "granflow.laws.closures:SteadyState"}},
        )
    ],
    "alias": [
        (
            "granflow-alias",
            "0.1",
            {"granflow.closures": {"my-dr": "granflow.laws.closures:DarcyReynolds"}},
        )
    ],
}


def write_setup(setup: str, root: Path) -> Path:
    """The fake distributions (and plugin module) of ``setup`` in a site folder ``root``."""
    root.mkdir(parents=True, exist_ok=True)
    for name, version, groups in SETUPS[setup]:
        info = root / f"{name.replace('-', '_')}-{version}.dist-info"
        info.mkdir(exist_ok=True)
        (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n")
        lines = []
        for group, eps in groups.items():
            lines += [f"[{group}]", *(f"{k} = {v}" for k, v in eps.items())]
        (info / "entry_points.txt").write_text("\n".join(lines) + "\n")
    (root / "granflow_fake_plugin.py").write_text(textwrap.dedent(PLUGIN_MODULE))
    return root


def _argv(case: Case, tmp: Path) -> list[str]:
    if case.scene is not None:
        (tmp / "scene.toml").write_bytes(case.scene)
    return [a.replace("{scene}", str(tmp / "scene.toml")) for a in case.argv]


@dataclasses.dataclass
class Outcome:
    code: object  # the exit status, or the name of the exception that escaped
    out: str
    err: str
    tb: str = ""


@contextlib.contextmanager
def _installed(setup: str, tmp: Path):
    from granflow import registry

    if not setup:
        yield
        return
    site = write_setup(setup, tmp / f"site-{setup}")
    sys.path.insert(0, str(site))
    registry.refresh()
    try:
        yield
    finally:
        sys.path.remove(str(site))
        sys.modules.pop("granflow_fake_plugin", None)
        registry.refresh()


@contextlib.contextmanager
def _memory(limit: float = 16e9):
    """A machine of ``limit`` bytes, so the memory rows do not depend on this one."""
    import granflow.scene

    real = getattr(granflow.scene, "memory_bytes", None)
    if real is not None:
        granflow.scene.memory_bytes = lambda: limit
    try:
        yield
    finally:
        if real is not None:
            granflow.scene.memory_bytes = real


def run_in_process(case: Case, tmp: Path) -> Outcome:
    from granflow.cli import main

    argv = _argv(case, tmp)
    out, err = io.StringIO(), io.StringIO()
    cwd = os.getcwd()
    os.chdir(tmp)  # an output given as '' must not land in the caller's folder
    try:
        with (
            _installed(case.setup, tmp),
            _memory(),
            warnings.catch_warnings(),
            contextlib.redirect_stdout(out),
            contextlib.redirect_stderr(err),
        ):
            warnings.simplefilter("default")
            try:
                code = main(argv)
            except SystemExit as exc:
                code = exc.code
            except BaseException as exc:
                return Outcome(
                    type(exc).__name__, out.getvalue(), err.getvalue(), traceback.format_exc()
                )
    finally:
        os.chdir(cwd)
    return Outcome(code, out.getvalue(), err.getvalue())


def _command() -> list[str]:
    script = Path(sys.executable).with_name("granflow")
    return [str(script)] if script.exists() else [sys.executable, "-m", "granflow.cli"]


def _env(case_setup: str, tmp: Path) -> dict[str, str]:
    env = dict(os.environ)
    if case_setup:
        site = write_setup(case_setup, tmp / f"site-{case_setup}")
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(site), env.get("PYTHONPATH")]))
    return env


def run_as_command(case: Case, tmp: Path, timeout: float = 120) -> Outcome:
    argv = _argv(case, tmp)
    p = subprocess.run(
        [*_command(), *argv],
        capture_output=True,
        text=True,
        cwd=tmp,
        env=_env(case.setup, tmp),
        timeout=timeout,
    )
    return Outcome(p.returncode, p.stdout, p.stderr, p.stderr if "Traceback" in p.stderr else "")


def problems(case: Case, got: Outcome) -> list[str]:
    """What is wrong with an outcome (empty: the row passes)."""
    if got.tb:
        return [f"traceback ({got.code})"]
    found = []
    errors = [ln for ln in got.err.splitlines() if ln.strip()]
    others = [ln for ln in errors if not ln.startswith("granflow: warning: ")]
    if got.code != case.code:
        found.append(f"exit {got.code}, expected {case.code}")
    if case.code == 0:
        if others:
            found.append(f"stderr {others}")
        if case.fragment not in got.out:
            found.append(f"output lacks {case.fragment!r}")
        if case.absent and case.absent in got.out:
            found.append(f"output holds {case.absent!r}")
        return found
    if len(others) != 1 or not others[0].startswith("granflow: error: "):
        found.append(f"not one error line: {others[:3]}")
        return found
    if case.fragment not in others[0]:
        found.append(f"message lacks {case.fragment!r}: {others[0][:200]}")
    if case.absent and case.absent in others[0]:
        found.append(f"message holds {case.absent!r}: {others[0][:200]}")
    return found


def ctrl_c_problems(tmp: Path, delay: float) -> list[str]:
    """Ctrl-C ``delay`` seconds after the command began importing (numpy mapped): one line
    and exit 130."""
    p = subprocess.Popen(
        [*_command(), "scenes"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp
    )
    maps = Path(f"/proc/{p.pid}/maps")
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and p.poll() is None:  # wait for the imports to start
        try:
            if "numpy" in maps.read_text():
                break
        except OSError:
            break
        time.sleep(0.002)
    time.sleep(delay)
    if p.poll() is not None:
        p.communicate()
        return []  # finished before the signal: nothing to check at this delay
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    lines = err.decode().strip().splitlines()
    found = ["traceback"] if "Traceback" in err.decode() else []
    if p.returncode != 130:
        found.append(f"exit {p.returncode}, expected 130")
    if lines != ["granflow: interrupted"]:
        found.append(f"stderr {lines[-3:]}")
    return found


# ----------------------------------------------------------------------------- tests


def test_the_suite_holds_every_case_of_the_issue():
    n = len(CASES) + 1  # + the Ctrl-C row
    print(f"bad-input suite: {n} cases ({sum(c.process for c in CASES) + 1} also as processes)")
    assert n >= 30 and len({c.id + c.argv[0] for c in CASES}) == len(CASES)


@pytest.mark.parametrize("case", CASES, ids=[f"{c.argv[0]}:{c.id}" for c in CASES])
def test_a_bad_input_gives_its_exit_code_and_one_line_naming_the_key(case, tmp_path):
    got = run_in_process(case, tmp_path)
    assert not problems(case, got), (problems(case, got), got.tb[-2000:])


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs /proc")
@pytest.mark.parametrize(
    "case", [c for c in CASES if c.process], ids=[c.id for c in CASES if c.process]
)
def test_as_a_command_the_exit_code_is_right_and_there_is_no_traceback(case, tmp_path):
    got = run_as_command(case, tmp_path)
    assert not problems(case, got), (problems(case, got), got.err[-2000:])


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs /proc")
def test_ctrl_c_during_the_imports_exits_130_with_one_line(tmp_path):
    for delay in CTRL_C_DELAYS:
        assert not ctrl_c_problems(tmp_path, delay), delay


# ----------------------------------------------------------------------------- measure


def _isolated(case: Case, tmp: Path, timeout: float) -> Outcome | None:
    """:func:`run_in_process` in a forked child, killed after ``timeout`` s (None: a hang, as
    a size without a bound is on a granflow without them)."""
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()

    def child():
        queue.put(dataclasses.asdict(run_in_process(case, tmp)))

    proc = ctx.Process(target=child)
    proc.start()
    try:
        return Outcome(**queue.get(timeout=timeout))
    except Exception:  # queue.Empty: the child hangs (or died)
        return None
    finally:
        proc.kill()
        proc.join()


def measure(timeout: float = 20.0) -> dict[str, int]:
    """Run every row (each in a forked child, killed after ``timeout`` s; the process rows
    as commands too; and Ctrl-C) and count the outcomes."""
    import tempfile

    counts = {"cases": len(CASES) + 1, "ok": 0, "tracebacks": 0, "hangs": 0, "wrong": 0}
    for case in CASES:
        with tempfile.TemporaryDirectory() as tmp:
            got = _isolated(case, Path(tmp), timeout)
            found = ["hang"] if got is None else problems(case, got)
            if case.process and not found:
                found = problems(case, run_as_command(case, Path(tmp)))
        kind = "ok"
        if found:
            first = found[0]
            kind = {"hang": "hangs", "traceback": "tracebacks"}.get(first.split(" ")[0], "wrong")
        counts[kind] += 1
        print(f"{kind:10s} {case.argv[0]:5s} {case.id[:44]:44s} {'; '.join(found)[:150]}")
    with tempfile.TemporaryDirectory() as tmp:
        found = [p for d in CTRL_C_DELAYS for p in ctrl_c_problems(Path(tmp), d)]
    kind = "ok" if not found else ("tracebacks" if "traceback" in found else "wrong")
    counts[kind] += 1
    print(f"{kind:10s} Ctrl-C during the imports {'; '.join(found)[:150]}")
    print(" ".join(f"{k}={v}" for k, v in counts.items()))
    return counts


if __name__ == "__main__":
    measure()
