"""`python -m l1_pneumatic_cosim diagram` draws the closed loop's block diagram that the README shows
(docs/closed-loop.png): the command writes it, at 150 dpi, the committed one is the command's in
size, and the diagram names every signal of the loop."""
from __future__ import annotations

import re
from pathlib import Path

from PIL import Image

from l1_pneumatic_cosim import figure
from l1_pneumatic_cosim.cli import main
from l1_pneumatic_cosim.report import diagram

ROOT = Path(__file__).resolve().parent.parent
COMMITTED = ROOT / diagram.DEFAULT_OUT


def test_the_command_writes_the_diagram(tmp_path, capsys):
    out = tmp_path / "d" / "closed-loop.png"
    assert main(["diagram", "--out", str(out)]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    with Image.open(out) as im, Image.open(COMMITTED) as committed:
        assert min(im.info["dpi"]) >= 149.9
        assert im.size == committed.size == (diagram.WIDTH_IN * figure.DPI, diagram.HEIGHT_IN * figure.DPI), \
            "docs/closed-loop.png is stale: run `python -m l1_pneumatic_cosim diagram --out docs/closed-loop.png`"
    assert [p.name for p in out.parent.iterdir()] == ["closed-loop.png"]      # no temporary file left


def test_the_diagram_names_every_signal_and_part():
    fig = diagram.closed_loop_figure()
    text = " ".join(t.get_text() for t in fig.axes[0].texts)
    plain = re.sub(r"[${}\\]", "", text).replace("hat ", "")
    for signal in diagram.SIGNALS:
        assert re.search(rf"(?<![\w]){signal}(?![\w])", plain), signal
    for part in ("reference generator", "controller FMU", "plant FMU", "observer", "bench sensors",
                 "perturbation", "1 µm", "200 Pa", "exact sensing (option"):
        assert part in text, part


def test_a_file_as_folder_is_one_error_line(tmp_path, capsys):
    (tmp_path / "f").write_text("")
    assert main(["diagram", "--out", str(tmp_path / "f" / "x.png")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is a file" in err
