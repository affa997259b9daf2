"""The FMU archive, unpacked only when it is safe to: relative paths, a bounded size, plain members."""
from __future__ import annotations

import zipfile
import zlib
from pathlib import Path

from l1_pneumatic_cosim.fmu.checks.report import Report

#: the most an FMU may unpack to (the declared sizes of its members, summed): a bound for
#: damaged or hostile archives; this project's FMUs unpack to about 1 MB
MAX_EXTRACTED_BYTES = 256 * 2**20


def _megabytes(n: int) -> str:
    return f"{n / 2**20:.1f} MiB"


def extract_archive(report: Report, fmu: Path, folder: Path, limit: int = MAX_EXTRACTED_BYTES) -> bool:
    """Unpacks the FMU into folder; False (with one FAIL line saying why) for a file that is
    missing or no ZIP archive, an archive that would unpack to more than `limit` bytes (checked
    on the sizes the archive declares, before anything is written: zipfile never unpacks a
    member beyond its declared size), unsafe paths, or a damaged member (bad CRC, broken
    compressed data)."""
    if not fmu.exists():
        report.add("the FMU file exists", False, "no such file")
        return False
    if not fmu.is_file() or not zipfile.is_zipfile(fmu):
        report.add("the file is a ZIP archive", False, "a folder" if fmu.is_dir() else "")
        return False
    try:
        with zipfile.ZipFile(fmu) as zf:
            infos = zf.infolist()
            bad = [i.filename for i in infos if "\\" in i.filename or i.filename.startswith("/")
                   or ".." in i.filename.split("/")]
            report.add("archive paths are relative with forward slashes", not bad, ", ".join(bad))
            if bad:
                return False
            size = sum(i.file_size for i in infos)
            report.add(f"archive unpacks to at most {_megabytes(limit)}", size <= limit, _megabytes(size))
            if size > limit:
                return False
            odd = [i.filename for i in infos if i.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED)
                   or i.flag_bits & 0x1]
            report.add("members stored or deflated, none encrypted (FMI 3.0 section 2.5)", not odd, ", ".join(odd))
            if odd:
                return False
            zf.extractall(folder)
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError) as e:
        report.add("archive members unpack intact (CRC and compressed data)", False, f"{type(e).__name__}: {e}")
        return False
    return True
