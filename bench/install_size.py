"""How much does ``pip install action-priors`` install, next to ``action-priors[server]``?

Builds two throw-away virtualenvs in a temporary directory, installs the repository into
each (without and with the server extra), prints each one's site-packages size in MB and
their ratio, and removes them. Needs the package index pip is configured with.
Run: ``.venv/bin/python bench/install_size.py``.
"""

from __future__ import annotations

import subprocess
import tempfile
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
INSTALLS = {"client only": str(ROOT), "with the server extra": f"{ROOT}[server]"}


def site_packages(env: Path) -> Path:
    (found,) = env.glob("lib/python*/site-packages")
    return found


def size_mb(directory: Path) -> float:
    """Bytes of every file under ``directory``, in MB (10**6 bytes), symlinks not followed."""
    files = (path for path in directory.rglob("*") if path.is_file() and not path.is_symlink())
    return sum(path.lstat().st_size for path in files) / 1e6


def installed_size(requirement: str, where: Path) -> float:
    """site-packages after ``pip install requirement`` into a new venv, less the venv's own
    (pip itself), so the figure is what the package brought."""
    venv.create(where, with_pip=True)
    empty = size_mb(site_packages(where))
    pip = [str(where / "bin" / "python"), "-m", "pip", "install", "--quiet", "--disable-pip-version-check"]
    subprocess.run([*pip, requirement], check=True)
    return size_mb(site_packages(where)) - empty


def main() -> None:
    sizes = {}
    with tempfile.TemporaryDirectory(prefix="install-size-") as tmp:
        for i, (name, requirement) in enumerate(INSTALLS.items()):
            sizes[name] = installed_size(requirement, Path(tmp) / f"env{i}")
            print(f"{name:<22} {sizes[name]:7.1f} MB", flush=True)
    client, server = sizes.values()
    print(f"{'ratio':<22} {server / client:7.1f}x (the server extra's install over the client's)")


if __name__ == "__main__":
    main()
