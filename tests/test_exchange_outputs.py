"""ssp, container and crosscheck find a bad --out before they build or run anything, and leave
nothing half-written (l1_pneumatic_cosim.recording.StagedFolder)."""
import pytest

from l1_pneumatic_cosim import cli


@pytest.mark.parametrize("command", [["ssp"], ["container"], ["crosscheck"]])
def test_a_file_as_out_is_refused_before_any_build(tmp_path, capsys, command):
    target = tmp_path / "taken"
    target.write_text("not a folder")
    fmu_dir = tmp_path / "no-fmus-here"       # --no-build: a late check would fail on the missing FMUs instead
    code = cli.main([*command, "--out", str(target), "--fmu-dir", str(fmu_dir), "--no-build"])
    err = capsys.readouterr().err
    assert code == 1 and f"output folder {target} is a file" in err
    assert target.read_text() == "not a folder" and not fmu_dir.exists()
