import os
import pathlib
import shutil

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def root():
    return ROOT


@pytest.fixture(scope="session")
def cli():
    """The magcal-cli binary: $MAGCAL_CLI, else the workspace's build."""
    for candidate in (os.environ.get("MAGCAL_CLI"), ROOT / "target/debug/magcal-cli", ROOT / "target/release/magcal-cli", shutil.which("magcal-cli")):
        if candidate and pathlib.Path(candidate).exists():
            return str(candidate)
    pytest.fail("magcal-cli not found: build it (cargo build -p magcal-cli) or set MAGCAL_CLI")
