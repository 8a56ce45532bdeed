"""Bad input to `wirescan capture`: one line on stderr, exit 2, before the link starts.

Each case is a config file and/or flags that used to start capture and then
crash, or that a user is likely to get wrong. The CLI's own ``main`` runs
in-process for the whole corpus (fast); a sample also runs as a real process,
with a timeout, to prove no traceback and no hang there. The link URI points
at a port nobody serves, with a 1 s link timeout: a case that got past the
checks would end in "no heartbeat" instead, which the test rejects.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import run_cli
from mavlink_helpers import free_port

from capture.cli import main

MOUNT_Q = "[mount]\nq_body_camera_xyzw = {}\n"
MOUNT_T = "[mount]\nt_body_camera_m = {}\n"

# (name, config text or None, extra flags, expected words in the one line)
CONFIG_CASES = [
    ("q zero", MOUNT_Q.format("[0, 0, 0, 0]"), [], "not a unit quaternion"),
    ("q not unit", MOUNT_Q.format("[1, 2, 3, 4]"), [], "not a unit quaternion"),
    ("q three values", MOUNT_Q.format("[0, 0, 1]"), [], "list of 4 numbers"),
    ("q five values", MOUNT_Q.format("[0, 0, 0, 1, 0]"), [], "list of 4 numbers"),
    ("q a string", MOUNT_Q.format('"identity"'), [], "list of 4 numbers"),
    ("q with nan", MOUNT_Q.format("[0, 0, 0, nan]"), [], "finite"),
    ("q with inf", MOUNT_Q.format("[0, 0, 0, inf]"), [], "finite"),
    ("q with a bool", MOUNT_Q.format("[true, 0, 0, 1]"), [], "must be a number"),
    ("q and tilt", "[mount]\nq_body_camera_xyzw = [0, 0, 0, 1]\ntilt_deg = -20\n", [],
     "not both"),
    ("t one value", MOUNT_T.format("[0.1]"), [], "list of 3 numbers"),
    ("t empty", MOUNT_T.format("[]"), [], "list of 3 numbers"),
    ("t four values", MOUNT_T.format("[0.1, 0, 0, 0]"), [], "list of 3 numbers"),
    ("t a scalar", MOUNT_T.format("5"), [], "list of 3 numbers"),
    ("t a string inside", MOUNT_T.format('["a", 0, 0]'), [], "must be a number"),
    ("t inf", MOUNT_T.format("[0, 0, inf]"), [], "finite"),
    ("t nested", MOUNT_T.format("[[0], 0, 0]"), [], "must be a number"),
    ("tilt a word", '[mount]\ntilt_deg = "down"\n', [], "must be a number"),
    ("tilt nan", "[mount]\ntilt_deg = nan\n", [], "finite"),
    ("yaw a bool", "[mount]\nyaw_deg = true\n", [], "must be a number"),
    ("yaw -inf", "[mount]\nyaw_deg = -inf\n", [], "finite"),
    ("unknown mount key", "[mount]\ntlit = 3\n", [], "unknown key(s) in [mount]: tlit"),
    ("sigma negative", "[prior]\nattitude_sigma_deg = -1\n", [], "greater than 0"),
    ("sigma zero", "[prior]\nattitude_sigma_deg = 0\n", [], "greater than 0"),
    ("sigma nan", "[prior]\nattitude_sigma_deg = nan\n", [], "finite"),
    ("sigma inf", "[prior]\nattitude_sigma_deg = inf\n", [], "finite"),
    ("sigma a string", '[prior]\nattitude_sigma_deg = "1"\n', [], "must be a number"),
    ("sigma a list", "[prior]\nattitude_sigma_deg = [1]\n", [], "must be a number"),
    ("stale sigma negative", "[prior]\nstale_attitude_sigma_deg = -5\n", [], "greater than 0"),
    ("stale sigma inf", "[prior]\nstale_attitude_sigma_deg = inf\n", [], "finite"),
    ("unknown prior key", "[prior]\nposition_sigma_m = 1\n", [], "unknown key(s) in [prior]"),
    ("min free negative", "[recording]\nmin_free_mb = -1\n", [], "at least 0"),
    ("min free a word", '[recording]\nmin_free_mb = "lots"\n', [], "must be a number"),
    ("min free nan", "[recording]\nmin_free_mb = nan\n", [], "finite"),
    ("min free inf", "[recording]\nmin_free_mb = inf\n", [], "finite"),
    ("unknown recording key", "[recording]\nmax_photos = 3\n", [], "unknown key(s)"),
    ("mount a value", "mount = 3\n", [], "must be a table"),
    ("camera a value", 'camera = "oak"\n', [], "must be a table"),
    ("prior a list", "prior = [1, 2]\n", [], "must be a table"),
    ("unknown section", "[foo]\nbar = 1\n", [], "unknown section [foo]"),
    ("toml syntax", "[mount\ntilt_deg = -20\n", [], "cannot read config"),
    ("toml bad value", "[mount]\ntilt_deg = -20 deg\n", [], "cannot read config"),
    ("toml duplicate key", "[mount]\ntilt_deg = 1\ntilt_deg = 2\n", [], "cannot read config"),
    ("pattern width a word", '[camera]\nwidth = "wide"\n', [], "width"),
    ("pattern width zero", "[camera]\nwidth = 0\n", [], "width"),
    ("pattern width fraction", "[camera]\nwidth = 640.5\n", [], "an integer"),
    ("pattern height negative", "[camera]\nheight = -480\n", [], "height"),
    ("pattern exposure negative", "[camera]\nexposure_s = -0.01\n", [], "exposure_s"),
    ("pattern exposure nan", "[camera]\nexposure_s = nan\n", [], "exposure_s"),
    ("pattern seed negative", "[camera]\nseed = -1\n", [], "seed"),
    ("uvc K short", "[camera]\nK = [1, 2, 3]\n", ["--camera", "uvc"], "list of 9"),
    ("uvc K zero focal", "[camera]\nK = [0, 0, 160, 0, 300, 120, 0, 0, 1]\n",
     ["--camera", "uvc"], "focal lengths"),
    ("uvc K with nan", "[camera]\nK = [300, 0, 160, 0, 300, 120, 0, 0, nan]\n",
     ["--camera", "uvc"], "finite numbers"),
    ("uvc D two values", "[camera]\nD = [0.1, 0.01]\n", ["--camera", "uvc"], "5 or 8"),
    ("uvc jpeg quality 101", "[camera]\njpeg_quality = 101\n", ["--camera", "uvc"],
     "1..100"),
    ("uvc latency negative", "[camera]\nlatency_s = -1\n", ["--camera", "uvc"], "latency_s"),
    ("uvc width a word", '[camera]\nwidth = "hd"\n', ["--camera", "uvc"], "width"),
]

FLAG_CASES = [
    ("trigger nan", ["--trigger", "interval:nans"], "finite positive"),
    ("trigger inf", ["--trigger", "interval:infs"], "finite positive"),
    ("trigger negative", ["--trigger", "interval:-1s"], "finite positive"),
    ("trigger zero", ["--trigger", "interval:0s"], "finite positive"),
    ("trigger distance nan", ["--trigger", "distance:nanm"], "finite positive"),
    ("trigger distance word", ["--trigger", "distance:farm"], "not a number"),
    ("trigger no unit", ["--trigger", "interval:2"], "interval:2s"),
    ("trigger wrong unit", ["--trigger", "distance:5s"], "interval:2s"),
    ("trigger unknown", ["--trigger", "every:2s"], "interval:2s"),
    ("trigger empty", ["--trigger", ""], "interval:2s"),
    ("trigger hex", ["--trigger", "interval:0x10s"], "not a number"),
    ("duration nan", ["--duration", "nan"], "--duration"),
    ("duration negative", ["--duration", "-5"], "--duration"),
    ("duration zero", ["--duration", "0"], "--duration"),
    ("duration inf", ["--duration", "inf"], "--duration"),
    ("duration a word", ["--duration", "long"], "invalid float"),
    ("link timeout inf", ["--link-timeout", "inf"], "--link-timeout"),
    ("link timeout negative", ["--link-timeout", "-1"], "--link-timeout"),
    ("camera unknown", ["--camera", "nope"], "no camera backend 'nope'"),
    ("camera empty", ["--camera", ""], "no camera backend"),
    ("unknown flag", ["--bogus"], "unrecognized arguments"),
    ("config missing", ["--config", "/nonexistent/c.toml"], "no such config file"),
    ("config a folder", ["--config", "/"], "cannot read config"),
    ("signing key missing", ["--signing-key", "/nonexistent/key"], "cannot read signing key"),
    ("connect not a device", ["--connect", "bogus"], "no such serial device"),
    ("connect bad baud", ["--connect", "/dev/null,fast"], "baud rate"),
    ("connect bad port", ["--connect", "udpin:127.0.0.1:notaport"], "port"),
    ("connect port 0", ["--connect", "udpout:127.0.0.1:0"], "port"),
    ("connect no port", ["--connect", "tcp:localhost"], "HOST:PORT"),
    ("connect bad host", ["--connect", "udpout:no.such.host.invalid:14550"], "not found"),
]


def base_args(out: Path, port: int) -> list[str]:
    return ["capture", "--connect", f"udpin:127.0.0.1:{port}", "--camera", "pattern",
            "--out", str(out), "--link-timeout", "1"]


def one_line_exit_2(code: int, err: str, expected: str) -> None:
    lines = err.strip().splitlines()
    assert code == 2, (code, err)
    assert len(lines) == 1, err
    assert "Traceback" not in err and "no heartbeat" not in err, err
    assert expected in lines[0], lines[0]


def _replace(args: list[str], extra: list[str]) -> list[str]:
    """Flags in ``extra`` replace the same flags in ``args``."""
    args = list(args)
    i = 0
    while i < len(extra):
        flag = extra[i]
        has_value = i + 1 < len(extra) and not extra[i + 1].startswith("--")
        if flag in args and has_value:
            args[args.index(flag) + 1] = extra[i + 1]
        else:
            args += extra[i:i + 1 + has_value]
        i += 1 + has_value
    return args


@pytest.mark.parametrize("name,config,flags,expected", CONFIG_CASES,
                         ids=[c[0] for c in CONFIG_CASES])
def test_bad_config(name, config, flags, expected, tmp_path: Path, capsys) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text(config)
    args = _replace(base_args(tmp_path / "out", free_port()) + ["--config", str(cfg)], flags)
    code = main(args)
    one_line_exit_2(code, capsys.readouterr().err, expected)


@pytest.mark.parametrize("name,flags,expected", FLAG_CASES, ids=[c[0] for c in FLAG_CASES])
def test_bad_flags(name, flags, expected, tmp_path: Path, capsys) -> None:
    args = _replace(base_args(tmp_path / "out", free_port()), flags)
    try:
        code = main(args)
    except SystemExit as exc:  # argparse's own errors exit through the parser
        code = exc.code
    one_line_exit_2(code, capsys.readouterr().err, expected)


def _out_cases(tmp_path: Path) -> list[tuple[str, str, str]]:
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    log_dir = tmp_path / "logdir"
    (log_dir / "flight.mcap").mkdir(parents=True)
    return [
        ("a file", str(a_file), "not a folder"),
        ("under a file", str(a_file / "sub"), "cannot create"),
        ("empty", "", "empty path"),
        ("flight.mcap a folder", str(log_dir), "is a folder"),
        ("in /proc", "/proc/wirescan-out", "cannot"),
    ]


def test_bad_out(tmp_path: Path, capsys) -> None:
    for name, out, expected in _out_cases(tmp_path):
        args = base_args(Path("x"), free_port())
        args[args.index("--out") + 1] = out
        code = main(args)
        err = capsys.readouterr().err
        one_line_exit_2(code, err, expected)


def test_empty_signing_key(tmp_path: Path, capsys) -> None:
    key = tmp_path / "key"
    key.write_text("")
    code = main(base_args(tmp_path / "o", free_port()) + ["--signing-key", str(key)])
    one_line_exit_2(code, capsys.readouterr().err, "empty")


@pytest.mark.parametrize("index", [0, 9, 21, 35, 43])
def test_bad_config_as_a_real_process(index: int, tmp_path: Path) -> None:
    _name, config, flags, expected = CONFIG_CASES[index]
    cfg = tmp_path / "c.toml"
    cfg.write_text(config)
    args = _replace(base_args(tmp_path / "out", free_port()) + ["--config", str(cfg)], flags)
    result = run_cli(*args, timeout=30)
    one_line_exit_2(result.returncode, result.stderr, expected)
    assert not (tmp_path / "out").exists(), "nothing is made before the input is checked"


@pytest.mark.parametrize("index", [0, 11, 26])
def test_bad_flags_as_a_real_process(index: int, tmp_path: Path) -> None:
    _name, flags, expected = FLAG_CASES[index]
    result = run_cli(*_replace(base_args(tmp_path / "out", free_port()), flags), timeout=30)
    one_line_exit_2(result.returncode, result.stderr, expected)
