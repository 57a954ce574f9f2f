"""`warpdem.kernels` is a symlink to the top-level kernels/ folder: it must import from the repository
root (the tests themselves do) and ship as a real folder inside an installed wheel."""

import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_kernels_import_from_the_repository_root():
    import warpdem.kernels.bodies as bodies

    assert Path(bodies.__file__).resolve().parent == (ROOT / "kernels").resolve()


def test_wheel_ships_the_kernels_as_real_files(tmp_path):
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(tmp_path),
            str(ROOT),
        ],
        check=True,
        capture_output=True,
    )
    wheel = next(tmp_path.glob("warpdem-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    for module in ("bodies", "contacts", "grid", "laws", "features", "arrays"):
        assert f"warpdem/kernels/{module}.py" in names
    # Every sub-package of the source tree ships (pyproject lists them explicitly).
    root = ROOT / "warpdem"
    for init in root.rglob("__init__.py"):
        package = init.parent.relative_to(ROOT).as_posix()
        assert f"{package}/__init__.py" in names, f"{package} is missing from the wheel (pyproject packages)"
