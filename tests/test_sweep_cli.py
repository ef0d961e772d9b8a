"""``granflow sweep`` on the command line: a bad command gets one line naming what was
expected, a sweep prints its table, a failed member gives exit status 3 with its error."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from granflow.cli import main
from granflow.runs.sweep_store import open_sweep

sys.path.insert(0, str(Path(__file__).parent))

from ensemble_fakes import TINY

SETS = [f"--set={t}" for t in TINY]


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--vary=layer.height_over_a"], "--vary 'layer.height_over_a': expected section.key="),
        (["--vary=layer.height_over_a=5", "--realizations=2"], "--realizations: expected 1"),
        (["--vary=layer.height_over_a=5", "--scheduler=nowhere"], "--scheduler: expected a"),
        (
            ["--vary=layer.height_over_a=5", "--scheduler=tcp://x:1", "--workers=2"],
            "--workers sets the local processes",
        ),
        (["--vary=layer.height_over_a=5", "--transport=client"], "it needs --scheduler"),
        (["--vary=layer.height_over_a=5", "--set=layer.heigth_over_a=3"], "did you mean"),
    ],
)
def test_a_bad_sweep_command_gets_one_line_naming_what_was_expected(args, words, tmp_path, capsys):
    code = main(["sweep", "dilation", *args, "-o", str(tmp_path / "s.zarr")])
    err = capsys.readouterr().err
    assert code == 2 and words in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "s.zarr").exists()


def test_a_sweep_prints_its_points_and_a_failed_member_exits_3(tmp_path, capsys):
    out = tmp_path / "s.zarr"
    vary = "--vary=layer.height_over_a=5,-1,10"
    code = main(["sweep", "dilation", *SETS, vary, "--workers=1", "-o", str(out)])
    cap = capsys.readouterr()
    assert code == 3
    assert "1 of 3 members failed" in cap.err and "expected a number > 0, got -1" in cap.err
    lines = cap.out.splitlines()
    assert lines[0].split()[:4] == ["point", "layer.height_over_a", "members", "status"]
    assert [ln.split()[3] for ln in lines[2:5]] == ["complete", "failed", "complete"]
    res = open_sweep(out)
    assert [p.status for p in res] == ["complete", "failed", "complete"]
    # the same command again: the good points are kept, the bad one fails again alone
    code = main(["sweep", "dilation", *SETS, vary, "--workers=1", "-o", str(out), "--quiet"])
    assert code == 3 and open_sweep(out).manifest[0]["finished"] == res.manifest[0]["finished"]


def test_without_vary_a_sweep_is_one_point_of_the_scene_itself(tmp_path, capsys):
    out = tmp_path / "one.zarr"
    code = main(["sweep", "dilation", *SETS, "--workers=1", "-o", str(out), "--quiet"])
    assert code == 0
    res = open_sweep(out)
    assert len(res) == 1 and res.overrides == [{}] and res[0].status == "complete"
    import granflow

    direct = granflow.run(granflow.load_scene("dilation", list(TINY)), progress=False)
    got = res[0].run.at_strain("Pp_bottom_over_Pext", 0.01)
    assert got == direct.at_strain("Pp_bottom_over_Pext", 0.01)
