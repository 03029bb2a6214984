"""deploy/: the systemd unit, install.sh and the example configs."""

from __future__ import annotations

import os
import re
import shutil
import stat
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import pytest

from swarmd import startup_env, zenoh_runtime
from swarmd.security import access_control_config, generate_ca, issue_certificate

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"
UNIT = DEPLOY / "swarmd@.service"
EXEC = "/opt/swarmd/venv/bin/swarmd"


def _tool(name: str, package: str) -> str:
    path = shutil.which(name)
    if path is None:
        if os.environ.get("CI"):
            pytest.fail(f"{name} not found: CI must `apt-get install -y {package}`")
        pytest.skip(f"{name} not found (apt-get install -y {package})")
    return path


def _verify(unit_text: str, tmp_path: Path) -> subprocess.CompletedProcess[str]:
    """systemd-analyze verify on a copy of the unit whose ExecStart binary exists here.

    verify checks that the ExecStart binary is executable; /opt/swarmd is not installed on
    a test machine, so the copy points at a stub with the same name and arguments.
    """
    analyze = _tool("systemd-analyze", "systemd")
    stub = tmp_path / "bin" / "swarmd"
    stub.parent.mkdir(exist_ok=True)
    stub.write_text("#!/bin/sh\nexit 0\n")
    stub.chmod(0o755)
    units = tmp_path / "units"
    units.mkdir(exist_ok=True)
    assert unit_text.count(EXEC) == 1
    (units / "swarmd@.service").write_text(unit_text.replace(EXEC, str(stub)))
    return subprocess.run(
        [analyze, "verify", "--man=no", str(units / "swarmd@r1.service")],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


def unit_settings(text: str) -> dict[str, list[str]]:
    settings: dict[str, list[str]] = {}
    section = ""
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("["):
            section = line.strip("[]")
            continue
        key, _, value = line.partition("=")
        settings.setdefault(f"{section}.{key}", []).append(value)
    return settings


# --- the unit ---------------------------------------------------------------------------


def test_unit_passes_systemd_analyze_verify(tmp_path: Path) -> None:
    result = _verify(UNIT.read_text(), tmp_path)
    # verify exits 0 on unknown keys and bad values and only prints them: any output fails.
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "" and result.stderr.strip() == "", result.stderr


def test_verify_would_catch_a_mistake(tmp_path: Path) -> None:
    text = UNIT.read_text()
    broken = text.replace("LockPersonality=yes", "LockPersonalty=yes").replace(
        "WatchdogSec=5", "WatchdogSec=fivish"
    )
    result = _verify(broken, tmp_path)
    assert "Unknown key" in result.stderr and "LockPersonalty" in result.stderr
    assert "fivish" in result.stderr


def test_unit_settings() -> None:
    s = unit_settings(UNIT.read_text())
    expected = {
        "Service.Type": "notify",
        "Service.NotifyAccess": "main",
        "Service.WatchdogSec": "5",
        "Service.ExecStart": f"{EXEC} run --config /etc/swarmd/%i.toml",
        "Service.Restart": "on-failure",
        "Service.RestartSec": "2",
        "Service.TimeoutStopSec": "10",
        "Service.User": "swarmd",
        "Service.Group": "swarmd",
        "Service.SupplementaryGroups": "dialout",
        "Service.StateDirectory": "swarmd/%i",
        "Service.ProtectSystem": "strict",
        "Service.ProtectHome": "yes",
        "Service.NoNewPrivileges": "yes",
        "Service.PrivateTmp": "yes",
        "Service.PrivateDevices": "no",
        "Service.ProtectKernelTunables": "yes",
        "Service.ProtectControlGroups": "yes",
        "Service.LockPersonality": "yes",
        "Service.RestrictAddressFamilies": "AF_UNIX AF_INET AF_INET6 AF_NETLINK",
        "Install.WantedBy": "multi-user.target",
    }
    for key, value in expected.items():
        assert s.get(key) == [value], key
    assert "Environment" not in s  # all of it lives in [Service]
    env = dict(v.split("=", 1) for v in s["Service.Environment"])
    assert env["SWARMD_DATA_DIR"] == "%S/swarmd/%i"
    assert env["MALLOC_ARENA_MAX"] == str(zenoh_runtime.MALLOC_ARENAS)
    for name, (value, _reader) in startup_env.ENVIRONMENT.items():
        assert env[name] == value, name  # the unit and the daemon's own defaults agree
    assert "char-ttyACM rw" in s["Service.DeviceAllow"]


# --- MemoryDenyWriteExecute=yes holds for the daemon's libraries --------------------------

_MDWE_PROBE = textwrap.dedent(
    """
    import ctypes, json, mmap, sys, time
    if sys.argv[1] == "mdwe":
        libc = ctypes.CDLL(None, use_errno=True)
        # PR_SET_MDWE(65), PR_MDWE_REFUSE_EXEC_GAIN(1): the kernel's MemoryDenyWriteExecute.
        if libc.prctl(65, 1, 0, 0, 0) != 0:
            print("NO-MDWE"); sys.exit(0)
        try:
            mmap.mmap(-1, 4096, prot=mmap.PROT_READ | mmap.PROT_WRITE | mmap.PROT_EXEC)
            print("NOT-ENFORCED"); sys.exit(0)
        except OSError:
            pass
    import numpy as np
    a = np.random.default_rng(0).random((200, 200))
    np.linalg.eigh(a @ a.T); np.fft.rfft(a)
    from cryptography.hazmat.primitives.asymmetric import ec
    ec.generate_private_key(ec.SECP256R1())
    import msgpack, pydantic, pymavlink.mavutil  # noqa: F401
    import swarmd.notify, swarmd.security  # noqa: F401
    cb = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_int)(lambda x: x + 1)
    assert cb(1) == 2
    import zenoh
    cfg = {"mode": "peer", "listen": {"endpoints": ["tcp/127.0.0.1:0"]},
           "scouting": {"multicast": {"enabled": False}}}
    got = []
    with zenoh.open(zenoh.Config.from_json5(json.dumps(cfg))) as s:
        sub = s.declare_subscriber("t/**", lambda x: got.append(1))
        for _ in range(50):
            s.put("t/a", b"x")
            if got:
                break
            time.sleep(0.02)
        sub.undeclare()
    assert got
    print("OK")
    """
)


def test_libraries_run_without_writable_executable_memory() -> None:
    def run(mode: str) -> str:
        proc = subprocess.run(
            [sys.executable, "-c", _MDWE_PROBE, mode],
            capture_output=True,
            text=True,
            timeout=120,
            cwd=ROOT,
            check=False,
        )
        assert proc.returncode == 0, proc.stderr[-2000:]
        return proc.stdout.strip().splitlines()[-1]

    assert run("plain") == "OK"
    outcome = run("mdwe")
    if outcome in ("NO-MDWE", "NOT-ENFORCED"):
        pytest.skip(f"kernel cannot emulate MemoryDenyWriteExecute here ({outcome}; needs >= 6.3)")
    assert outcome == "OK"


# --- install.sh ---------------------------------------------------------------------------


def test_install_sh_passes_shellcheck() -> None:
    shellcheck = _tool("shellcheck", "shellcheck")
    proc = subprocess.run(
        [shellcheck, str(DEPLOY / "install.sh")], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 0, proc.stdout


def _checkout_copy(dest: Path) -> Path:
    # pip builds in the source tree (build/, *.egg-info): keep that out of the real checkout.
    ignore = shutil.ignore_patterns(
        ".git", ".venv", "build", "*.egg-info", "__pycache__", ".*_cache", "runs", "swarm-keys"
    )
    shutil.copytree(ROOT, dest, ignore=ignore)
    return dest


def _install(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["bash", str(DEPLOY / "install.sh"), *args],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )


def test_install_sh_into_a_prefix(tmp_path: Path) -> None:
    src = _checkout_copy(tmp_path / "src")
    prefix = tmp_path / "root"
    keys = tmp_path / "keys"
    (keys / "robots").mkdir(parents=True)
    ca = generate_ca()
    (keys / "ca.crt").write_bytes(ca.cert_pem)
    (keys / "ca.key").write_bytes(ca.key_pem)
    for name in ("r1", "r2"):
        issued = issue_certificate(ca, name, "robot")
        (keys / "robots" / f"{name}.crt").write_bytes(issued.cert_pem)
        (keys / "robots" / f"{name}.key").write_bytes(issued.key_pem)
    example = DEPLOY / "examples" / "explorer-serial.toml"
    common = [
        "--prefix", str(prefix), "--source", str(src), "--python", sys.executable,
        # Dependencies are the venv's business on a robot; here only the project itself.
        "--pip-args", "--no-deps", "--config", str(example), "--keys", str(keys),
    ]  # fmt: skip

    first = _install(*common, "r1")
    assert first.returncode == 0, first.stderr + first.stdout

    etc = prefix / "etc"
    unit = etc / "systemd" / "system" / "swarmd@.service"
    assert unit.read_text() == UNIT.read_text()
    link = etc / "systemd" / "system" / "multi-user.target.wants" / "swarmd@r1.service"
    assert link.is_symlink() and os.readlink(link) == "/etc/systemd/system/swarmd@.service"
    assert (etc / "swarmd" / "r1.toml").read_text() == example.read_text()
    assert stat.S_IMODE((etc / "swarmd").stat().st_mode) == 0o750
    assert stat.S_IMODE((etc / "swarmd" / "r1.toml").stat().st_mode) == 0o640
    assert stat.S_IMODE((etc / "swarmd" / "keys" / "r1.key").stat().st_mode) == 0o640
    assert (etc / "swarmd" / "keys" / "r1.crt").read_bytes() == (
        keys / "robots" / "r1.crt"
    ).read_bytes()
    assert not (etc / "swarmd" / "keys" / "ca.key").exists(), "the CA key must stay home"
    assert (etc / "swarmd" / "keys" / "ca.crt").exists()

    opt = prefix / "opt" / "swarmd"
    swarmd = opt / "venv" / "bin" / "swarmd"
    assert os.access(swarmd, os.X_OK)
    assert (opt / "share" / "README.md").exists()
    assert {p.name for p in (opt / "share" / "examples").iterdir()} == {
        p.name for p in (DEPLOY / "examples").glob("*.toml")
    }
    # Only a stdlib-only module imports in a --no-deps venv; it proves the package landed.
    check = subprocess.run(
        [str(opt / "venv" / "bin" / "python"), "-c", "import swarmd.notify"],
        capture_output=True, text=True, check=False, cwd=tmp_path,
    )  # fmt: skip
    assert check.returncode == 0, check.stderr

    # Again, with a local edit and a second robot: nothing of the operator's is overwritten.
    (etc / "swarmd" / "r1.toml").write_text("# edited\n")
    second = _install(*common, "--no-systemctl", "r1", "r2")
    assert second.returncode == 0, second.stderr + second.stdout
    assert "kept existing" in second.stdout
    assert (etc / "swarmd" / "r1.toml").read_text() == "# edited\n"
    assert (etc / "swarmd" / "r2.toml").exists()
    assert (etc / "swarmd" / "keys" / "r2.key").exists()
    # --no-systemctl: r2 was not enabled.
    assert not (link.parent / "swarmd@r2.service").exists()
    assert os.access(swarmd, os.X_OK)


def test_install_sh_refuses_bad_input(tmp_path: Path) -> None:
    prefix = str(tmp_path / "root")
    for args, message in [
        (["--prefix", prefix, "bad/name"], "bad robot name"),
        (["--prefix", prefix, "--bogus"], "unknown option"),
        (["--prefix", prefix, "--source", str(tmp_path), "r1"], "not a swarmd checkout"),
        (["--prefix", prefix, "--config", str(tmp_path / "none.toml"), "r1"], "does not exist"),
        (["--prefix", prefix, "--keys", str(tmp_path), "r1"], "no ca.crt"),
        (["--prefix", prefix, "--python", "python2.7-nope", "r1"], "no interpreter"),
    ]:
        proc = _install(*args)
        assert proc.returncode == 2, (args, proc.stderr)
        assert message in proc.stderr, (args, proc.stderr)
    assert _install("--help").returncode == 0


# --- example configs ----------------------------------------------------------------------

EXAMPLES = sorted((DEPLOY / "examples").glob("*.toml"))


def test_the_four_examples_exist() -> None:
    assert {p.name for p in EXAMPLES} == {
        "explorer-serial.toml",
        "explorer-udp.toml",
        "dd-blocker-lte-router.toml",
        "lab-plain-tcp.toml",
    }


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_example_config_shape(path: Path) -> None:
    cfg = tomllib.loads(path.read_text())
    for key in ("swarm", "agent", "role", "data_dir", "loop", "dynamics", "workspace", "zenoh"):
        assert key in cfg, key
    assert cfg["role"] in ("explorer", "dd_blocker")
    assert cfg["data_dir"] == f"/var/lib/swarmd/{cfg['agent']}"
    assert set(cfg["loop"]) == {"rate_hz", "ck_publish_hz", "peer_timeout_s"}
    assert cfg["dynamics"]["model"] == "unicycle"
    ws = set(cfg["workspace"])
    assert ws in (
        {"width_m", "height_m"},
        {"width_m", "height_m", "origin_lat", "origin_lon"},
        {"sw_lat", "sw_lon", "ne_lat", "ne_lon"},
    )
    z = cfg["zenoh"]
    assert z["mode"] in ("peer", "client")
    # Peer loss must be noticed later than a link lease can flap.
    assert cfg["loop"]["peer_timeout_s"] * 1000 >= z["lease_ms"]
    mav = cfg["vehicle"]["mavlink"]
    assert cfg["vehicle"]["backend"] == "mavlink" and mav["allow_arm"] is False
    assert re.match(r"^(/dev/tty(ACM|USB|THS|S)\d+|udp(in|out):.+:\d+)$", mav["connection"])
    endpoints = [*z["listen"], *z["connect"]]
    if "tls" in z:
        t = z["tls"]
        assert t["ca"] == "/etc/swarmd/keys/ca.crt"
        assert t["cert"] == f"/etc/swarmd/keys/{cfg['agent']}.crt"
        assert t["key"] == f"/etc/swarmd/keys/{cfg['agent']}.key"
        assert all(e.startswith("tls/") for e in endpoints), endpoints
        acl = z["acl"]
        assert cfg["agent"] in acl["robots"]
        access_control_config(cfg["swarm"], acl["robots"], acl["operators"], acl["routers"])
        if z["mode"] == "client":
            assert acl["routers"], "clients talk through a router, which the ACL must trust"
    else:
        assert path.name.startswith("lab-"), "only the lab example may go without TLS"
        assert all(e.startswith("tcp/127.") for e in endpoints), endpoints
