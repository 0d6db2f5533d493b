import subprocess
import sys

import pytest

from marvo import cli
from marvo.errors import MarvoError


def test_help_lists_every_documented_command(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for name in ["demo", "synth", "match", "run", "eval", "pgo", "train", "bench", "vocab"]:
        assert name in out


def test_marvo_error_becomes_one_line_and_exit_code_2(monkeypatch, capsys):
    def boom(**kwargs):
        raise MarvoError("seq/mav0/cam0/sensor.yaml: missing 'intrinsics'; add intrinsics: [fx, fy, cx, cy]")

    import marvo.geometry.pose as target

    monkeypatch.setattr(target, "boom", boom, raising=False)
    parser_main = cli.main
    monkeypatch.setattr(cli, "_BENCH", {**cli._BENCH, "synth": "marvo.geometry.pose:boom"})
    rc = parser_main(["bench", "synth"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and "sensor.yaml" in err


def test_bad_resolution_is_rejected_by_the_parser():
    r = subprocess.run([sys.executable, "-m", "marvo.cli", "synth", "dive", "/tmp/x", "--resolution", "640by480"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "WxH" in r.stderr


def test_no_command_prints_help_and_fails():
    assert cli.main([]) == 2
