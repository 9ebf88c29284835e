"""Offscreen rendering writes a real picture (EGL/OSMesa headless)."""

import numpy as np
from PIL import Image

from nao_mjx import render


def test_render_cli_writes_png(tmp_path):
    out = tmp_path / "stand.png"
    assert render.main(["--object", "box", "--height", "15", "--pose", "stand", "--settle", "0",
                        "--size", "160x120", "--out", str(out)]) == 0
    pixels = np.asarray(Image.open(out))
    assert pixels.shape == (120, 160, 3)
    assert pixels.std() > 10  # not a blank frame


def test_render_cli_rejects_bad_object(tmp_path, capsys):
    assert render.main(["--object", "sofa", "--height", "15", "--out",
                        str(tmp_path / "x.png")]) == 2
    assert "unknown object" in capsys.readouterr().err
    assert not (tmp_path / "x.png").exists()


def test_render_seated_demo_through_the_c_placement(tmp_path):
    out = tmp_path / "seated.png"
    assert render.main(["--object", "ball", "--height", "15", "--pose", "seated", "--settle",
                        "0", "--size", "160x120", "--out", str(out)]) == 0
    assert np.asarray(Image.open(out)).std() > 10
