"""Robots never import matplotlib; figures are the `plots` extra, and say so when missing."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DAEMON_MODULES = [
    "swarmd.cli",
    "swarmd.daemon",
    "swarmd.core",
    "swarmd.config",
    "swarmd.bus",
    "swarmd.recorder",
    "swarmd.store",
    "swarmd.security",
    "swarmd.vehicle.sim",
    "swarmd.vehicle.mavlink",
]
# What a Python without the extra sees: `import matplotlib` fails.
WITHOUT_PLOTS = "import sys; sys.modules['matplotlib'] = None\n"


def python(code: str, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=cwd
    )


def test_the_daemon_imports_no_matplotlib() -> None:
    imports = "; ".join(f"import {m}" for m in DAEMON_MODULES)
    result = python(
        f"{imports}\nimport sys\n"
        "from swarmd.cli import main\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'matplotlib'))"
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"


def swarmctl_without_plots(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return python(
        WITHOUT_PLOTS
        + f"sys.path.insert(0, {str(ROOT)!r})\n"
        + "from tools.cli import main\n"
        + f"main({args!r})",
        cwd=cwd,
    )


def test_sim_without_the_extra_says_how_to_install_it(tmp_path: Path) -> None:
    result = swarmctl_without_plots(["sim", "bimodal", "--duration", "1"], tmp_path)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install 'swarmd[plots]'" in lines[0], result.stderr
    assert "--no-figures" in lines[0]
    assert not (tmp_path / "runs").exists(), "refused before running"
    # Without figures the run needs no matplotlib.
    plain = swarmctl_without_plots(
        ["sim", "bimodal", "--duration", "1", "--no-figures", "--out", "run"], tmp_path
    )
    assert plain.returncode == 0, plain.stderr
    assert (tmp_path / "run" / "summary.json").exists()


def test_plot_without_the_extra_says_how_to_install_it(tmp_path: Path) -> None:
    result = swarmctl_without_plots(["plot", str(tmp_path)], tmp_path)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install 'swarmd[plots]'" in lines[0], result.stderr
    helped = swarmctl_without_plots(["--help"], tmp_path)
    assert helped.returncode == 0 and "plot" in helped.stdout, helped.stderr
