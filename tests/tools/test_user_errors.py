"""A user's mistake ends in one line on stderr and an exit code, never a traceback.

In-process: `swarmd run` and `swarmctl` through their `main`.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import pytest

from swarmd.cli import EXIT_CONFIG
from swarmd.cli import main as swarmd_main
from tools.cli import main as swarmctl

PLAIN = 'swarm = "s"\nagent = "a1"\ndata_dir = "{data}"\n'
TLS = PLAIN + (
    '[zenoh]\nlisten = ["tls/127.0.0.1:0"]\nconnect = ["tls/127.0.0.1:7447"]\n'
    '[zenoh.tls]\nca = "{keys}/ca.crt"\ncert = "{keys}/a1.crt"\nkey = "{keys}/a1.key"\n'
)


def one_line(text: str) -> str:
    lines = text.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in text, text
    return lines[0]


def swarmd_run(config: Path, env: dict[str, str] | None = None) -> tuple[int, str]:
    err = io.StringIO()
    with pytest.MonkeyPatch.context() as patch, contextlib.redirect_stderr(err):
        for name, value in (env or {}).items():
            patch.setenv(name, value)
        with pytest.raises(SystemExit) as exit_:
            swarmd_main(["run", "--config", str(config)])
    return int(exit_.value.code or 0), err.getvalue()


def run_swarmctl(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    with pytest.raises(SystemExit) as exit_:
        swarmctl(args)
    return int(exit_.value.code or 0), capsys.readouterr().err


@pytest.fixture
def tls_config(tmp_path: Path) -> Path:
    path = tmp_path / "robot.toml"
    path.write_text(TLS.format(data=tmp_path / "data", keys=tmp_path / "missing-keys"))
    return path


def test_swarmd_with_missing_certificates(tls_config: Path) -> None:
    code, err = swarmd_run(tls_config)
    assert code == EXIT_CONFIG
    assert "missing-keys" in one_line(err) and "cannot read" in err


@pytest.mark.parametrize(
    "args",
    [
        ["peers"],
        ["watch", "--count", "1"],
        ["event", "ee", "--at", "0.1,0.1"],
        ["command", "clear"],
    ],
)
def test_swarmctl_with_missing_certificates(
    tls_config: Path, args: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    code, err = run_swarmctl([*args, "--config", str(tls_config)], capsys)
    assert code == 2
    assert "CA certificate" in one_line(err) and "does not exist" in err


def test_router_with_missing_certificates(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "nope"
    code, err = run_swarmctl(
        [
            "router",
            "--listen",
            "tls/127.0.0.1:0",
            "--tls-ca",
            str(missing / "ca.crt"),
            "--tls-cert",
            str(missing / "r.crt"),
            "--tls-key",
            str(missing / "r.key"),
        ],
        capsys,
    )
    assert code == 2 and "does not exist" in one_line(err)


@pytest.mark.parametrize(
    ("variable", "value", "field"),
    [
        ("SWARMD_LOOP__RATE_HZ", "abc", "loop.rate_hz"),
        ("SWARMD_LOOP__NOPE", "1", "loop.nope"),
        ("SWARMD_K", "0", "k"),
        ("SWARMD_LOOP", "3", "loop"),
    ],
)
def test_environment_errors_name_the_variable(
    tmp_path: Path, variable: str, value: str, field: str
) -> None:
    config = tmp_path / "robot.toml"
    config.write_text(PLAIN.format(data=tmp_path / "data"))
    code, err = swarmd_run(config, env={variable: value})
    assert code == EXIT_CONFIG
    line = one_line(err)
    assert line.startswith(f"swarmd: {variable}={value!r} (environment): {field}: "), line
    assert str(config) not in line


def test_environment_in_a_cross_field_error_is_named(tmp_path: Path) -> None:
    config = tmp_path / "robot.toml"
    config.write_text(PLAIN.format(data=tmp_path / "data"))
    code, err = swarmd_run(config, env={"SWARMD_LOOP__CK_PUBLISH_HZ": "50"})
    assert code == EXIT_CONFIG
    assert "SWARMD_LOOP__CK_PUBLISH_HZ from the environment" in one_line(err)


def test_swarmctl_output_folder_that_cannot_be_made(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    code, err = run_swarmctl(
        ["sim", "bimodal", "--duration", "0.5", "--no-figures", "--out", str(blocker / "run")],
        capsys,
    )
    assert code == 2 and str(blocker) in one_line(err)


def test_bad_seeds_are_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    code, err = run_swarmctl(["bench", "coverage", "--seeds", "abc"], capsys)
    assert code == 2 and "'abc' is not a seed" in err and "Traceback" not in err


def test_a_malformed_endpoint_is_final(tmp_path: Path) -> None:
    # Zenoh refuses the config itself: no retry can fix it, so the config exit code (the
    # unit's RestartPreventExitStatus); a port in use is retried (test_daemon_networks).
    config = tmp_path / "robot.toml"
    config.write_text(
        PLAIN.format(data=tmp_path / "data") + '[zenoh]\nlisten = ["bogus"]\nconnect = []\n'
    )
    code, err = swarmd_run(config)
    assert code == EXIT_CONFIG
    assert "Endpoints must be of the form" in err.strip().splitlines()[-1]
