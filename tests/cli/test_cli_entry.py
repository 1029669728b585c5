"""``python -m gpbppo`` and ``gpbppo --version``, as a user's shell runs them."""

import subprocess
import sys

from gpbppo._version import __version__


def test_python_m_gpbppo_is_the_command_line():
    done = subprocess.run(
        [sys.executable, "-m", "gpbppo", "--help"], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("usage: gpbppo") and "--version" in done.stdout


def test_version_is_printed_without_importing_jax():
    code = (
        "import sys; from gpbppo.cli import main\n"
        "try:\n    main(['--version'])\nexcept SystemExit as e:\n    assert e.code == 0\n"
        "assert 'jax' not in sys.modules, 'gpbppo --version imported jax'"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == f"gpbppo {__version__}"
    done = subprocess.run(
        [sys.executable, "-m", "gpbppo", "--version"], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0 and done.stdout.strip() == f"gpbppo {__version__}"
