"""Fixtures of the command-line tests."""

import tempfile
from pathlib import Path

import pytest


@pytest.fixture()
def readonly_dir(tmp_path) -> Path:
    """A folder in which no file can be created (a chmod-ed folder, or /sys when running as root)."""
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o555)
    candidates = [d, Path("/sys")]
    for c in candidates:
        try:
            with tempfile.NamedTemporaryFile(dir=c):
                pass
        except OSError:
            yield c
            break
    else:
        pytest.skip("no read-only folder available here")
    d.chmod(0o755)
