"""Files written all at once (l1_pneumatic_cosim.recording): a write that fails half-way leaves
the file as it was and no temporary file beside it; a generated block or section replaces only
its own text. The study commands, the README blocks, the model document and every figure write
through these."""
from __future__ import annotations

import json
import os
import stat

import pytest

from l1_pneumatic_cosim import figure
from l1_pneumatic_cosim.recording import atomic_path, replace_block, write_section, write_text

BEGIN, END = "<!-- s: generated -->", "<!-- end of s -->"


def _only(folder):
    """The names in `folder` (a temporary file left behind would show here)."""
    return sorted(p.name for p in folder.iterdir())


def test_a_write_that_fails_half_way_leaves_the_file_as_it_was(tmp_path):
    path = tmp_path / "doc.md"
    path.write_text("old\n")
    with pytest.raises(RuntimeError, match="disk full"):
        with atomic_path(path) as tmp:
            tmp.write_text("half of the new")
            raise RuntimeError("disk full")
    assert path.read_text() == "old\n"
    assert _only(tmp_path) == ["doc.md"]


def test_a_write_that_ends_replaces_the_file_and_keeps_its_mode(tmp_path):
    path = tmp_path / "run.sh"
    path.write_text("old\n")
    os.chmod(path, 0o750)
    assert write_text(path, "new µ π\n") == path
    assert path.read_text(encoding="utf-8") == "new µ π\n"
    assert stat.S_IMODE(path.stat().st_mode) == 0o750
    assert _only(tmp_path) == ["run.sh"]


def test_a_new_file_gets_the_mode_open_would_give_it(tmp_path):
    mask = os.umask(0o022)
    try:
        write_text(tmp_path / "new" / "f.txt", "x")
    finally:
        os.umask(mask)
    assert stat.S_IMODE((tmp_path / "new" / "f.txt").stat().st_mode) == 0o644


@pytest.mark.skipif(os.name == "nt", reason="symbolic links need privileges on Windows")
def test_a_symbolic_link_is_followed_and_kept(tmp_path):
    target = tmp_path / "real.md"
    target.write_text("old\n")
    link = tmp_path / "link.md"
    link.symlink_to(target)
    write_text(link, "new\n")
    assert link.is_symlink() and target.read_text() == "new\n"


def test_write_section_replaces_its_own_section_only(tmp_path):
    path = tmp_path / "study.md"
    path.write_text(f"# head\n\n{BEGIN}\nold rows\n{END}\n\n## after\n{END}\n")
    write_section(path, BEGIN, END, f"{BEGIN}\nnew rows\n{END}")
    # the text after the section's first END (even a second END) is kept as it was
    assert path.read_text() == f"# head\n\n{BEGIN}\nnew rows\n{END}\n\n## after\n{END}\n"


def test_write_section_appends_to_a_document_without_it_or_makes_one(tmp_path):
    path = tmp_path / "study.md"
    path.write_text("# head\n\n\n")
    write_section(path, BEGIN, END, f"{BEGIN}\nrows\n{END}")
    assert path.read_text() == f"# head\n\n{BEGIN}\nrows\n{END}\n"
    fresh = tmp_path / "fresh.md"
    write_section(fresh, BEGIN, END, f"{BEGIN}\nrows\n{END}")
    assert fresh.read_text() == f"\n\n{BEGIN}\nrows\n{END}\n"


def test_a_section_without_its_end_marker_is_refused_and_nothing_changes(tmp_path):
    path = tmp_path / "study.md"
    damaged = f"# head\n{BEGIN}\nrows, the end marker deleted by hand\n"
    path.write_text(damaged)
    with pytest.raises(ValueError, match="no <!-- end of s -->"):
        write_section(path, BEGIN, END, f"{BEGIN}\nnew\n{END}")
    assert path.read_text() == damaged            # not appended a second time


def test_replace_block_changes_the_block_and_refuses_a_file_without_one(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{BEGIN}\nold\n{END}\noutro\n")
    replace_block(readme, BEGIN, END, "new\n\n")
    assert readme.read_text() == f"intro\n{BEGIN}\nnew\n{END}\noutro\n"
    other = tmp_path / "other.md"
    other.write_text("no markers\n")
    with pytest.raises(ValueError, match="has no block"):
        replace_block(other, BEGIN, END, "new")
    assert other.read_text() == "no markers\n"


def test_a_figure_whose_save_fails_half_way_leaves_the_old_png(tmp_path):
    fig, ax = figure.subplots(figsize=(2, 1))
    ax.plot([0, 1], [0, 1])
    path = figure.save(fig, tmp_path / "f.png")
    old = path.read_bytes()
    # PIL fails in its encoder after it has written the PNG's first chunks to the open file:
    # saved in place, the old picture would be gone and a 124-byte stub left
    with pytest.raises(TypeError):
        figure.save(fig, path, pil_kwargs={"compress_level": "not a number"})
    assert path.read_bytes() == old
    assert _only(tmp_path) == ["f.png"]


@pytest.mark.parametrize("module", ["bench_sensing", "bench_adaptive"])
def test_the_study_section_commands_replace_their_section_and_readme_rows(module, tmp_path, monkeypatch):
    """What `python -m l1_pneumatic_cosim.study.<module>` writes, with its section's content
    stubbed (computing it takes minutes: tests/test_readme.py holds the real one to the docs)."""
    import importlib
    mod = importlib.import_module(f"l1_pneumatic_cosim.study.{module}")
    new = f"{mod.BEGIN}\nnew section\n{mod.END}"
    monkeypatch.setattr(mod, "section", lambda *_: (new, "new rows") if module == "bench_sensing" else (new, {}))
    doc = tmp_path / "tracking-study.md"
    doc.write_text(f"# study\n\n{mod.BEGIN}\nold section\n{mod.END}\n\n## next\n")
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{mod.README_BEGIN}\nold rows\n{mod.README_END}\n" if module == "bench_sensing" else "")
    args = ["--out", str(doc)] + (["--readme", str(readme)] if module == "bench_sensing" else [])
    assert mod.main(args) == 0
    assert doc.read_text() == f"# study\n\n{new}\n\n## next\n"
    if module == "bench_sensing":
        assert readme.read_text() == f"intro\n{mod.README_BEGIN}\nnew rows\n{mod.README_END}\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["README.md", "tracking-study.md"]


def test_a_readme_without_the_rows_block_is_refused_before_any_run(tmp_path, monkeypatch, capsys):
    from l1_pneumatic_cosim.study import bench_sensing
    monkeypatch.setattr(bench_sensing, "section", lambda: pytest.fail("the runs started"))
    doc, readme = tmp_path / "study.md", tmp_path / "README.md"
    readme.write_text("a README whose generated rows were deleted\n")
    assert bench_sensing.main(["--out", str(doc), "--readme", str(readme)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"python -m l1_pneumatic_cosim.study.bench_sensing: error: {readme} has no block "
                   f"{bench_sensing.README_BEGIN} ... {bench_sensing.README_END}"]
    assert not doc.exists() and readme.read_text() == "a README whose generated rows were deleted\n"


def test_a_study_whose_section_lost_its_end_marker_is_refused_before_any_run(tmp_path, monkeypatch, capsys):
    from l1_pneumatic_cosim.study import bench_adaptive
    monkeypatch.setattr(bench_adaptive, "section", lambda *_: pytest.fail("the runs started"))
    doc = tmp_path / "study.md"
    damaged = f"# study\n{bench_adaptive.BEGIN}\nrows, the end marker deleted by hand\n"
    doc.write_text(damaged)
    assert bench_adaptive.main(["--out", str(doc)]) == 1
    assert capsys.readouterr().err.strip() == (f"python -m l1_pneumatic_cosim.study.bench_adaptive: error: {doc} has "
                                               f"{bench_adaptive.BEGIN} but no {bench_adaptive.END} after it")
    assert doc.read_text() == damaged and sorted(p.name for p in tmp_path.iterdir()) == ["study.md"]


def test_a_figure_is_saved_in_the_format_its_suffix_names(tmp_path):
    fig, ax = figure.subplots(figsize=(2, 1))
    ax.plot([0, 1], [0, 1])
    assert figure.save(fig, tmp_path / "f.pdf").read_bytes()[:5] == b"%PDF-"
    assert b"<svg" in figure.save(fig, tmp_path / "f.svg").read_bytes()[:500]
    assert figure.save(fig, tmp_path / "f.PNG").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.PNG", "f.pdf", "f.svg"]


def test_the_check_before_the_runs_reads_a_block_as_the_write_after_them(tmp_path):
    """An end marker only before its begin marker is no block: check_block refuses what
    replace_block would refuse (check_block used to pass it, and replace_block then failed)."""
    from l1_pneumatic_cosim.errors import CosimError
    from l1_pneumatic_cosim.recording import check_block, check_section
    readme = tmp_path / "README.md"
    swapped = f"intro\n{END}\nold\n{BEGIN}\noutro\n"
    readme.write_text(swapped)
    with pytest.raises(CosimError, match="has no block"):
        check_block(readme, BEGIN, END)
    with pytest.raises(ValueError, match="has no block"):
        replace_block(readme, BEGIN, END, "new")
    with pytest.raises(CosimError, match="but no <!-- end of s --> after it"):
        check_section(readme, BEGIN, END)
    with pytest.raises(ValueError, match="but no <!-- end of s --> after it"):
        write_section(readme, BEGIN, END, f"{BEGIN}\nnew\n{END}")
    assert readme.read_text() == swapped


def test_the_variant5_ablation_command_runs_on_the_named_folder_and_writes_its_runs(tmp_path, fmu_dir, monkeypatch,
                                                                                     capsys):
    from l1_pneumatic_cosim.study import gain_ablation
    seen = []
    res = {"table": [{"case": "nominal", "mean_abs_e": 1e-4}], "reference": {"reference": []}}
    monkeypatch.setattr(gain_ablation, "run_study", lambda folder: seen.append(folder) or res)
    monkeypatch.setattr(gain_ablation, "report", lambda r: ["| the table |"] if r is res else pytest.fail("other runs"))
    assert gain_ablation.main([str(fmu_dir), str(tmp_path / "runs.json")]) == 0
    assert seen == [fmu_dir] and json.loads((tmp_path / "runs.json").read_text()) == res
    assert capsys.readouterr().out == "| the table |\n"


def test_the_variant5_ablation_command_refuses_a_folder_it_cannot_make_in_one_line(tmp_path, monkeypatch, capsys):
    from l1_pneumatic_cosim.study import gain_ablation
    monkeypatch.setattr(gain_ablation, "run_study", lambda folder: pytest.fail("the runs started"))
    (tmp_path / "a-file").write_text("")
    assert gain_ablation.main([str(tmp_path / "a-file" / "fmus")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("python -m l1_pneumatic_cosim.study.gain_ablation: error: cannot create the FMU folder ")
    assert err.count("\n") == 1
