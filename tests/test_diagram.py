"""``eic-drake diagram``: Drake's Graphviz description of a closed loop, rendered by ``dot``."""

import shutil

import pytest

from eic_drake.cli import main
from eic_drake.commands.diagram import INSTALL_HINT

#: Blocks every EIC closed loop has (``AddNamedSystem`` names in closed_loop.py).
BLOCKS = ["plant", "controller", "saturation", "encoders", "estimator", "reference", "log", "log_signals"]


@pytest.mark.skipif(shutil.which("dot") is None, reason="Graphviz 'dot' not installed (CI installs it); "
                    "test_missing_dot_exits_2_with_one_line_hint covers the other branch")
def test_svg_names_the_blocks(tmp_path, capsys):
    out = tmp_path / "loop.svg"
    code = main(["diagram", "furuta-eic", "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    text = out.read_text()
    assert text.lstrip().startswith("<?xml") and "<svg" in text
    # the Furuta loop has the DC motor between saturation and plant, and the impact block
    for block in BLOCKS + ["motor", "push"]:
        assert f"name={block}" in text, block
    assert "EicFamilyController" in text


def test_missing_dot_exits_2_with_one_line_hint(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))  # a folder without Graphviz
    out = tmp_path / "loop.png"
    assert main(["diagram", "leg3-eic", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"eic-drake: error: {INSTALL_HINT}"
    assert len(err.splitlines()) == 1
    assert not out.exists()


def test_dot_source_needs_no_graphviz_and_follows_overrides(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))
    out = tmp_path / "sub" / "loop.dot"
    assert main(["diagram", "leg3-peic", "--set", "robot=leg3_b2", "--out", str(out)]) == 0
    text = out.read_text()
    assert text.startswith("digraph")
    for block in BLOCKS:
        assert f"name={block}" in text, block
    assert "name=motor" not in text  # the leg is torque-driven: no DC motor block
    assert "name=push" not in text  # leg3-peic has no disturbance: no impact block
    assert "leg3_b2" in text  # the overridden robot's model instance


@pytest.mark.parametrize("argv, message", [
    (["diagram", "furuta-eic", "--out", "loop.txt"], "--out must end in"),
    (["diagram", "no-such-experiment", "--out", "loop.dot"], "unknown experiment"),
    (["diagram", "furuta-eic", "--depth", "0", "--out", "loop.dot"], "--depth must be >= 1"),
])
def test_user_errors_exit_2(argv, message, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert message in capsys.readouterr().err
