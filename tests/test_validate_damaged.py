"""`cosim validate` on damaged files: a missing file, a corrupted member, an archive that would
unpack to gigabytes. Each is FAIL lines for that FMU, never a traceback, and the FMUs after it
on the command line are still checked."""
from __future__ import annotations

import argparse
import shutil
import zipfile
import zlib
from pathlib import Path

import pytest

from l1_pneumatic_cosim.fmu import validate
from l1_pneumatic_cosim.fmu.checks import archive, runtime
from l1_pneumatic_cosim.fmu.checks.report import Report

PLANT = "PneumaticActuator"


def corrupt_member(fmu: Path, out: Path, member_suffix: str = ".dll") -> Path:
    """A copy of fmu with bytes flipped inside one member's compressed data; the file index
    (central directory and local headers) stays intact."""
    data = bytearray(fmu.read_bytes())
    with zipfile.ZipFile(fmu) as zf:
        info = next(i for i in zf.infolist() if i.filename.endswith(member_suffix))
    local_name_len = int.from_bytes(data[info.header_offset + 26:info.header_offset + 28], "little")
    local_extra_len = int.from_bytes(data[info.header_offset + 28:info.header_offset + 30], "little")
    start = info.header_offset + 30 + local_name_len + local_extra_len
    middle = start + info.compress_size // 2
    for k in range(middle, middle + 64):
        data[k] ^= 0x5A
    out.write_bytes(bytes(data))
    return out


def zip_bomb(fmu: Path, out: Path, size: int) -> Path:
    """A copy of fmu plus resources/zeros.bin, `size` bytes of zeros (deflated to ~0.1%)."""
    shutil.copyfile(fmu, out)
    chunk = bytes(1 << 20)
    with zipfile.ZipFile(out, "a", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        with zf.open("resources/zeros.bin", "w", force_zip64=True) as f:
            for _ in range(size // len(chunk)):
                f.write(chunk)
    return out


def failed_names(report: Report) -> list[str]:
    return [c.name for c in report.failed]


def test_a_missing_file_is_one_clear_fail(tmp_path):
    report = validate.validate(tmp_path / "nowhere.fmu", compile_sources=False)
    assert [(c.name, c.detail) for c in report.checks] == [("the FMU file exists", "no such file")]
    assert "FAIL  the FMU file exists: no such file" in report.text()


def test_a_file_that_is_no_zip_archive(tmp_path):
    (tmp_path / "text.fmu").write_text("not a zip")
    assert failed_names(validate.validate(tmp_path / "text.fmu", compile_sources=False)) == ["the file is a ZIP archive"]


def test_a_corrupted_member_is_one_fail_line(plant_fmu, tmp_path):
    bad = corrupt_member(plant_fmu, tmp_path / "corrupt.fmu")
    with pytest.raises((zipfile.BadZipFile, zlib.error)):  # the damage is real: plain zipfile refuses it
        zipfile.ZipFile(bad).extractall(tmp_path / "plain")
    report = validate.validate(bad, compile_sources=False)
    assert failed_names(report) == ["archive members unpack intact (CRC and compressed data)"]
    assert any(word in report.failed[0].detail for word in ("BadZipFile", "error")), report.failed[0].detail


def test_an_oversized_archive_is_refused_before_unpacking(plant_fmu, tmp_path, monkeypatch):
    bomb = zip_bomb(plant_fmu, tmp_path / "bomb.fmu", archive.MAX_EXTRACTED_BYTES + (1 << 20))
    assert bomb.stat().st_size < 5 * 2**20
    monkeypatch.setattr(zipfile.ZipFile, "extractall", lambda *a, **k: pytest.fail("unpacked the bomb"))
    report = validate.validate(bomb, compile_sources=False)
    assert failed_names(report) == ["archive unpacks to at most 256.0 MiB"]
    detail = report.failed[0].detail
    assert detail.endswith(" MiB") and 257.0 <= float(detail.split()[0]) < 260.0, detail


def test_an_archive_within_the_limit_is_unpacked(plant_fmu, tmp_path):
    report = Report(plant_fmu)
    assert archive.extract_archive(report, plant_fmu, tmp_path)
    assert (tmp_path / "modelDescription.xml").is_file() and not report.failed


@pytest.mark.slow       # over a second: an end-to-end run
def test_validate_goes_on_after_a_damaged_fmu(plant_fmu, tmp_path, capsys):
    """On the command line: the missing, the corrupted and the oversized FMU each fail, the good
    one after them is still checked and passes."""
    fmus = [tmp_path / "missing.fmu", corrupt_member(plant_fmu, tmp_path / "corrupt.fmu"),
            zip_bomb(plant_fmu, tmp_path / "bomb.fmu", archive.MAX_EXTRACTED_BYTES + (1 << 20)), plant_fmu]
    args = argparse.Namespace(fmus=[str(f) for f in fmus], no_compile=True, fmu_dir=None, no_build=True)
    assert validate.cmd_validate(args) == 1
    out = capsys.readouterr().out
    assert out.rstrip().endswith("1 of 4 FMUs passed")
    assert "Traceback" not in out
    per_fmu = out.split(f"{plant_fmu}:")[1]
    assert " failed," in per_fmu and "-> " in per_fmu and " 0 failed" in per_fmu


@pytest.mark.parametrize("version", [2, 3])
def test_the_runtime_checks_of_both_versions_pass_and_catch_a_wrong_token(fmu_dir, tmp_path, version):
    """check_runtime, one function over both FMI versions: all its checks pass with the token of
    the description, and instantiation fails (the checks stop there) with another."""
    from fmpy import read_model_description
    from l1_pneumatic_cosim.fmu import build as fmu_build

    fmu = fmu_build.version_dir(fmu_dir, version) / f"{PLANT}.fmu"
    zipfile.ZipFile(fmu).extractall(tmp_path)
    md = read_model_description(str(tmp_path))
    token = md.instantiationToken if version == 3 else md.guid
    good = Report(fmu)
    runtime.check_runtime(good, tmp_path, token, PLANT, md.fmiVersion)
    assert len(good.checks) == (7 if version == 2 else 6) and not good.failed, good.text()
    bad = Report(fmu)
    runtime.check_runtime(bad, tmp_path, "{00000000-0000-0000-0000-000000000000}", PLANT, md.fmiVersion)
    assert [c.name for c in bad.failed] == [next(c.name for c in good.checks if " with the " in c.name)]
